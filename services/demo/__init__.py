"""``humanav demo``: the scenario runner — every person profile × controller law, in simulation.

- :mod:`services.demo.plan` — the runs (:class:`~services.demo.plan.RunSpec`, :func:`~services.demo.plan.plan_specs`)
  and each law's controller settings.
- :mod:`services.demo.stack` — the runs through the real stack (router + services, sim motor driver), in
  parallel robot slots.
- :mod:`services.demo.in_process` — the runs in this process without the bus (ground-truth pose; for
  parameter studies — the real stack's numbers are the ones of record).
- :mod:`services.demo.runner` — :func:`~services.demo.runner.run_demo`: run, summarise, write the files.
- :mod:`services.demo.records`, :mod:`services.demo.plots` — the files.

Output (``out``, default ``demo-out/``): ``metrics.json`` (runs + summary), ``trajectories_<map>.png``
(every run over the behavioural map), ``torque_<map>.png`` and ``confidence_<map>.png`` (traces over
time), ``runs/*.npz`` (raw series) and ``logs/``.
"""
