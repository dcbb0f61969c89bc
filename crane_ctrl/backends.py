"""The one backend table: every name of ``settings.BACKENDS`` and what runs it.

=========  ==================================================================
fast       ``fast.FastHinfController``: fused CasADi step + checked Newton
reference  ``controller.ReferenceHinfController``: ``hinf.solve_hinf_are`` (SciPy-checked)
c          ``cbackend.CHinfController``: the C step (csrc/crane_hinf.c) in the Python loop
c-loop     ``cbackend.run_loop_c``: the whole closed loop in C (csrc/crane_sim.c)
auto       (default) per run the fastest of c-loop, c, fast that runs it (``resolve_backend``)
=========  ==================================================================

The first three are per-sample controllers of one contract
(``controller.HinfControllerBase``); ``c-loop`` replaces ``loop.run_loop`` as a
whole and takes the same arguments (``loop.run_loop`` dispatches to it).
"""

from functools import lru_cache

from .cbackend import CHinfController, load_library, run_loop_c
from .controller import ReferenceHinfController
from .errors import CraneError
from .fast import FastHinfController
from .settings import BACKENDS, check_choice, check_max_iter

#: backend name -> controller class (one sample at a time, in the Python loop)
CONTROLLERS = {"fast": FastHinfController, "reference": ReferenceHinfController,
               "c": CHinfController}
#: backend name -> function replacing loop.run_loop (the whole loop elsewhere)
WHOLE_LOOP = {"c-loop": run_loop_c}
#: the backend name that stands for "the fastest that runs this run" (resolve_backend)
AUTO = "auto"


@lru_cache(maxsize=1)
def c_library_available() -> bool:
    """True if the C library loads (building it first if needed); False without a
    working C compiler or library (then ``auto`` uses the Python path)."""
    try:
        load_library()
    except (CraneError, OSError):
        return False
    return True


def resolve_backend(config, *, rho_schedule=None, per_sample: bool = False) -> str:
    """The backend that runs a run of ``config``: ``config.backend``, or for ``auto`` the
    fastest one that supports the run, all of which give the same results (the C loop
    and the C step equal the fast path to round-off; tests/test_clib.py,
    tests/test_loop.py):

    1. ``c-loop`` (the whole loop in C), unless ``per_sample`` (a controller object is
       wanted), ``config.warm_start`` is False or a ``rho_schedule`` is given;
    2. ``c`` (the C step in the Python loop), unless a ``rho_schedule`` is given;
    3. ``fast``, also whenever the C library cannot be built or loaded.
    """
    if config.backend != AUTO:
        return config.backend
    if rho_schedule is None and c_library_available():
        if not per_sample and config.warm_start:
            return "c-loop"
        return "c"
    return "fast"


def make_controller(params, tuning, config, *, rho_schedule=None):
    """The H-infinity controller of ``config.backend`` (a per-sample backend).

    Raises
    ------
    ValueError
        For ``c-loop`` (it is not a per-sample controller: use ``loop.run_loop``), or
        a ``rho_schedule`` with the C step (it takes rho from its tuning struct).
    """
    check_choice("backend", config.backend, BACKENDS)
    backend = resolve_backend(config, rho_schedule=rho_schedule, per_sample=True)
    check_max_iter(backend, config.max_iter)  # auto may resolve to fast
    if backend in WHOLE_LOOP:
        raise ValueError(f"backend {backend!r} runs the whole loop, not one sample; "
                         f"per-sample backends: {tuple(CONTROLLERS)}")
    kw = dict(policy=config.riccati_policy, warm_start=config.warm_start)
    if backend == "c":
        if rho_schedule is not None:
            raise ValueError("rho_schedule is not supported by the C backend")
        ctrl = CHinfController(params, tuning, max_iter=config.max_iter, **kw)
    else:
        ctrl = CONTROLLERS[backend](params, tuning, rho_schedule=rho_schedule, **kw)
    ctrl.set_rho_fallback(config.rho_fallback, backoff=config.rho_backoff)  # () off
    return ctrl
