"""Real-time runtime: the simulation's controllers against a rig, with a watchdog and a safe state.

- :mod:`pamarm.runtime.interface`: the rig interface (sensor frame, command, backend).
- :mod:`pamarm.runtime.protocol`: the framed binary rig protocol (serial and UDP).
- :mod:`pamarm.runtime.backends`: ``sim`` (the plant in another process over UDP) and ``serial``.
- :mod:`pamarm.runtime.plant`: the simulated rig in real time (also behind ``pamarm rig-emulator``).
- :mod:`pamarm.runtime.loop`: the deadline loop, loop statistics, safe state.
- :mod:`pamarm.runtime.safety`: the hazard budget, the watchdog's frame checks, command limits, the safe command.
- :mod:`pamarm.runtime.log`, :mod:`pamarm.runtime.text` (outside text made safe), :mod:`pamarm.runtime.daq`.

User documentation: ``docs/runtime.md``; the protocol: ``docs/serial_protocol.md``.
"""
