"""The one backend table: every name of ``settings.BACKENDS`` and what runs it.

=========  ==================================================================
fast       ``fast.FastHinfController``: fused CasADi step + checked Newton (default)
reference  ``controller.ReferenceHinfController``: ``hinf.solve_hinf_are`` (SciPy-checked)
c          ``cbackend.CHinfController``: the C step (csrc/crane_hinf.c) in the Python loop
c-loop     ``cbackend.run_loop_c``: the whole closed loop in C (csrc/crane_sim.c)
=========  ==================================================================

The first three are per-sample controllers of one contract
(``controller.HinfControllerBase``); ``c-loop`` replaces ``loop.run_loop`` as a
whole and takes the same arguments (``loop.run_loop`` dispatches to it).
"""

from .cbackend import CHinfController, run_loop_c
from .controller import ReferenceHinfController
from .fast import FastHinfController
from .settings import BACKENDS, check_choice

#: backend name -> controller class (one sample at a time, in the Python loop)
CONTROLLERS = {"fast": FastHinfController, "reference": ReferenceHinfController,
               "c": CHinfController}
#: backend name -> function replacing loop.run_loop (the whole loop elsewhere)
WHOLE_LOOP = {"c-loop": run_loop_c}


def make_controller(params, tuning, config, *, rho_schedule=None):
    """The H-infinity controller of ``config.backend`` (a per-sample backend).

    Raises
    ------
    ValueError
        For ``c-loop`` (it is not a per-sample controller: use ``loop.run_loop``), or
        a ``rho_schedule`` with the C step (it takes rho from its tuning struct).
    """
    check_choice("backend", config.backend, BACKENDS)
    if config.backend in WHOLE_LOOP:
        raise ValueError(f"backend {config.backend!r} runs the whole loop, not one sample; "
                         f"per-sample backends: {tuple(CONTROLLERS)}")
    kw = dict(policy=config.riccati_policy, warm_start=config.warm_start)
    if config.backend == "c":
        if rho_schedule is not None:
            raise ValueError("rho_schedule is not supported by the C backend")
        return CHinfController(params, tuning, max_iter=config.max_iter, **kw)
    return CONTROLLERS[config.backend](params, tuning, rho_schedule=rho_schedule, **kw)
