"""Running the loop against the simulated rig (``--backend sim``), shared by the runtime's tests and
the tests that check a law or a preset on the lockstep rig."""

from pamarm.runtime.backends import SimBackend
from pamarm.runtime.log import RunLog
from pamarm.runtime.loop import run_loop

# relaxed watchdog for runs that must not trip on a loaded machine
RELAXED = {"frame_timeout": 0.5, "max_deadline_misses": 100000, "command_timeout": 5.0}


def run(rig, *, fault=None, lockstep=False, log_dir=None, **kw):
    """One run of ``rig`` on the simulated rig (its process forked once its plant is compiled);
    returns the loop's report."""
    backend = SimBackend(rig, fault=fault, lockstep=lockstep)
    log = RunLog(log_dir, {"backend": backend.name}) if log_dir else None
    try:
        backend.open(rig.controller.sample_period, rig.safety.command_timeout)
        report = run_loop(rig, backend, log=log, **kw)
    finally:
        backend.close()
        if log:
            log.close()
    return report
