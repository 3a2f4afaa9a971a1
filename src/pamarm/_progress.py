"""One progress style for every command (and the Python API with ``progress=True``): a tqdm bar
on stderr with the count, the rate and the time left; notes as lines above it; nothing with
``--quiet``. Before the first run of a process, :func:`prepare_kernel` loads (or, the first time
on a machine, compiles) the simulation kernel and says so when that takes a while.
"""

from __future__ import annotations

import re
import sys

from pamarm._interrupt import StopsDeferred

NOTICE = ("compiling the simulation kernel (once per machine and pamarm version, up to a minute; later runs "
          "load it from the cache)")

_prepared = False
_prepared_batch = False


class Progress:
    """A progress bar for ``desc`` (``sweep``, ``compare``, ...) in ``unit`` (``run``).

    Call it as the studies do, ``progress(done, total)`` (an extra ``resumed`` count is allowed),
    or feed it the studies' text messages with :meth:`message` (``"sweep: 12/51 cases ..."``)."""

    def __init__(self, desc: str, *, quiet: bool = False, unit: str = "run", notebook: bool = False,
                 prefix: str = "pamarm"):
        self.desc, self.quiet, self.unit, self.notebook, self.prefix = desc, quiet, unit, notebook, prefix
        self.bar = None
        self._phase = None

    def _tqdm(self):
        tqdm = None
        if self.notebook:  # a widget in a notebook, where ipywidgets is there (else the text bar)
            try:
                import ipywidgets  # noqa: F401

                from tqdm.auto import tqdm
            except ImportError:
                tqdm = None
        if tqdm is None:
            from tqdm import tqdm
        tqdm.monitor_interval = 0  # no monitor thread (worker processes are forked)
        return tqdm

    def _open(self, total: int, initial: int = 0, desc: str | None = None):
        self.close()
        tqdm = self._tqdm()
        with StopsDeferred():  # a bar cut half-built by Ctrl-C printed a traceback when it was collected
            self.bar = tqdm(total=total, initial=initial, unit=self.unit, file=sys.stderr, dynamic_ncols=True,
                            mininterval=0.25, desc=desc or self.desc, smoothing=0.1, leave=True)

    def __call__(self, done: int, total: int, resumed: int = 0) -> None:
        if self.quiet:
            return
        if self.bar is None:
            self._open(total, initial=done)
            if resumed:
                self.note(f"resuming: {resumed} of {total} cases already done")
            return
        if total != self.bar.total:  # an estimate that was refined (tune's count of runs)
            self.bar.total = total
        self.bar.update(done - self.bar.n)

    def note(self, text: str) -> None:
        """One line on stderr (above the bar, if there is one)."""
        if self.quiet:
            return
        line = f"{self.prefix} {self.desc}: {text}" if self.prefix else text
        if self.bar is not None:
            self.bar.write(line, file=sys.stderr)
        else:
            sys.stderr.write(line + "\n")
            sys.stderr.flush()

    _COUNT = re.compile(r"^(?P<phase>[^:]+): (?P<done>\d+)/(?P<total>\d+)\b")

    def message(self, text: str) -> None:
        """A study's progress message: ``"PHASE: DONE/TOTAL ..."`` moves a bar for that phase,
        anything else is a note."""
        if self.quiet:
            return
        m = self._COUNT.match(text)
        if m is None:
            self.note(text)
            return
        phase, done, total = m.group("phase"), int(m.group("done")), int(m.group("total"))
        if self.bar is None or self._phase != phase or self.bar.total != total:
            self._phase = phase
            self._open(total, desc=f"{self.desc}: {phase}")
        self.bar.update(done - self.bar.n)
        if done >= total:
            self.close()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def prepare_kernel(rig, *, quiet: bool = False, say=None, batch: bool = False) -> None:
    """Run the rig for one control sample, so that the compiled kernel is loaded (or compiled, the
    first time on a machine) before the study starts: forked workers then inherit it, and a
    compile is announced before it starts (when numba's disk cache does not hold the kernel for
    this source, :func:`pamarm.sim.setup.compile_notice`) instead of looking like a hang. Errors
    are left to the real run. ``batch``: also the batch kernel of sweeps (:mod:`pamarm.sim.batch`)."""
    global _prepared, _prepared_batch
    if (_prepared and (_prepared_batch or not batch)) or rig.sim.integrator == "reference":
        return
    from pamarm.params import PamarmError
    from pamarm.sim import setup
    from pamarm.sim.engine import simulate

    def notice():
        if quiet:
            return
        if say is not None:
            say(NOTICE)
        else:
            sys.stderr.write(f"pamarm: {NOTICE}\n")
            sys.stderr.flush()

    previous, setup.compile_notice = setup.compile_notice, notice
    try:
        short = rig.replace(sim={"duration": rig.controller.sample_period})
        simulate(short, throw=False)
        _prepared = True
        if batch:
            from pamarm.sim.batch import run_setups

            run_setups([setup.Setup(short)])
            _prepared_batch = True
    except PamarmError:
        pass
    finally:
        setup.compile_notice = previous
