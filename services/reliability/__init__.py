"""Reliability suite (issue 10): faults, malformed input, load and soak, data safety, loop latency.

The library behind ``humanav bench faults | fuzz | soak | load | datasafety | loop | api`` and
tests/faults/. Everything runs real processes on a loopback router (:class:`services.harness.Harness`).

- :mod:`services.reliability.common` — ReliabilityError, the online services (from services.registry),
  a throw-away API's environment.
- :mod:`services.reliability.faults` — :class:`~services.reliability.faults.MissionRun` (a simulated
  mission with fault injection), :func:`~services.reliability.faults.run_fault_matrix`.
- :mod:`services.reliability.fuzz` — malformed payloads on every subscribed key, exact rejection counts.
- :mod:`services.reliability.soak` — resident memory of every process over a soak.
- :mod:`services.reliability.load` — the API under concurrent status / destination clients.
- :mod:`services.reliability.datasafety` — kill -9 of the API and of behavioural-map builds.
- :mod:`services.reliability.loop` — control-loop latency, odometry → torque command.
- :mod:`services.reliability.api_latency` — destination → Mission latency through the API process.
"""
