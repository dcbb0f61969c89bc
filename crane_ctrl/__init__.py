"""crane-hinf runtime: nonlinear H-infinity control of a two-cable 3-DOF crane.

Reads the generated model in ``generated/``; never imports SymPy.

Layers (docs/architecture.md; imports point down, tested):
  apps      sim, sweep, compare, bench, report, config, ``python -m crane_ctrl``
  driver    experiment (a scenario run -> time series + metrics)
  loop      loop.run_loop
  backends  backends (the table), controller (the contract), fast, cbackend, cbuild
  library   model, hinf, hkf, offsetfree, plant, refs, cables, baselines, metrics, scenarios
  settings  settings (every setting declared once), errors
"""

__version__ = "0.1.0"
