"""DAQ adapters without hardware: the channel map, scaling, and the missing-library message.
(The drivers themselves are untested without a card; see pamarm.runtime.daq.)"""

import math

import pytest

from pamarm.params import ParameterError
from pamarm.runtime.daq import DaqBackend, load_channel_map, open_daq_backend
from pamarm.runtime.interface import Command, RigError
from pamarm.runtime.loop import run_loop

MAP = """
[channels]
encoder = "Dev1/ctr0"
force_flexor = "Dev1/ai0"
force_extensor = "Dev1/ai1"
pressure_flexor = "Dev1/ai2"
pressure_extensor = "Dev1/ai3"
valve_flexor = "Dev1/ao0"
valve_extensor = "Dev1/ao1"
brake = "Dev1/ao2"
[scale]
force_flexor = [100.0, 0.0]
force_extensor = [100.0, 0.0]
pressure_flexor = [100000.0, -5000.0]
pressure_extensor = [100000.0, 0.0]
valve_flexor = [50000.0, 0.0]
valve_extensor = [50000.0, 0.0]
brake = [1.0, 0.0]
[encoder]
counts_per_rev = 4096
zero_angle = 0.0
"""


@pytest.fixture
def map_file(tmp_path):
    p = tmp_path / "map.toml"
    p.write_text(MAP)
    return p


def test_channel_map_is_strict(map_file, tmp_path):
    assert load_channel_map(map_file)["encoder"]["counts_per_rev"] == 4096
    bad = tmp_path / "bad.toml"
    bad.write_text(MAP.replace("brake = [1.0, 0.0]", "brake = [0.0, 0.0]"))
    with pytest.raises(ParameterError, match=r"scale.brake = \[0.0, 0.0\]"):
        load_channel_map(bad)
    bad.write_text(MAP + "\n[extra]\n")
    with pytest.raises(ParameterError, match=r"unknown table \[extra\]"):
        load_channel_map(bad)
    bad.write_text(MAP.replace('brake = "Dev1/ao2"\n', ""))
    with pytest.raises(ParameterError, match="missing key channels.brake"):
        load_channel_map(bad)


@pytest.mark.parametrize("kind,package", [("nidaqmx", "pamarm[nidaqmx]"), ("labjack", "pamarm[labjack]")])
def test_missing_driver_library_says_what_to_install(rig, map_file, kind, package):
    backend = open_daq_backend(f"{kind}:{map_file}", rig)
    try:
        import importlib

        importlib.import_module("nidaqmx" if kind == "nidaqmx" else "labjack.ljm")
        pytest.skip("the driver library is installed")
    except ImportError:
        pass
    with pytest.raises(RigError, match=package.replace("[", r"\[").replace("]", r"\]")):
        backend.open(1e-3, 0.05)


class FakeCard:
    """A card whose inputs read fixed voltages; records what is written."""

    def __init__(self):
        self.written = []

    def read_inputs(self):
        return [2.0, 1.8, 1.0, 0.7]

    def read_counter(self):
        return 512  # an eighth of a turn

    def write_outputs(self, volts):
        self.written.append(list(volts))

    def close(self):
        pass


def test_software_timed_loop_scales_inputs_and_outputs(rig, map_file):
    card = FakeCard()

    class Fake(DaqBackend):
        def _connect(self):
            return card

    r = rig.replace(controller={"sample_period": 0.01}, sim={"duration": 0.05}, sensors={"velocity": "difference"},
                    safety={"frame_timeout": 0.5, "max_deadline_misses": 1000})
    backend = Fake("fake", load_channel_map(map_file))
    backend.open(0.01, 0.05)
    report = run_loop(r, backend)
    backend.close()
    assert report.safe_state is None and report.loops + report.skipped_frames == 6  # a late host skips samples
    row = report.data[0]
    assert row[1] == pytest.approx(2 * math.pi / 8)  # angle from counts
    assert row[3] == pytest.approx(100000.0 * 1.0 - 5000.0)  # pressure gain and offset
    assert row[7] == pytest.approx(200.0)  # force
    # the valve command in volts is the commanded pressure over the gain
    assert card.written[0][0] == pytest.approx(row[5] / 50000.0)
    # a command per answered sample, then the safe state: a card holds its outputs, so a normal end
    # leaves it safe too
    assert len(card.written) == report.loops + 1
    last = report.data[-1]
    assert card.written[-1] == pytest.approx(backend._volts(Command(last[5], last[6], r.safety.safe_brake_command)))


def test_a_late_host_samples_the_card_under_the_current_sample_s_number(map_file):
    """Software timing that fell behind: the card is read now, as the sample due now (sequence
    numbers skipped), never as a burst of samples that are already past."""
    import time

    class Fake(DaqBackend):
        def _connect(self):
            return FakeCard()

    backend = Fake("fake", load_channel_map(map_file))
    backend.open(0.01, 0.05)
    backend.start()
    assert backend.read(time.monotonic() + 1.0).seq == 0
    time.sleep(0.045)  # the host stalls for four and a half periods
    frame = backend.read(time.monotonic() + 1.0)
    assert frame.seq >= 4 and backend.read(-math.inf) is None  # a deadline in the past: nothing waits
    backend.close()
