"""Cross-check the paper's printed formulas (derive/paper.py) against the derivation.

Each check compares a printed formula with its derived counterpart
(``derive.lagrange.derive()``, ``derive.flatness.flat_maps()``, an independent
derivation of Sections 3-5 in ``linearization``, ``control``, ``filtering``) or
with another printed formula that states the same quantity. A check *agrees*
only when

1. the difference reduces to zero symbolically (a decision procedure for
   rational functions of sin(x5), cos(x5): the numerator is reduced modulo
   sin^2 + cos^2 - 1; otherwise ``sympy.simplify``), and
2. it vanishes numerically at seeded random points of state, input,
   accelerations and parameters.

A nonzero numerical difference is a disagreement; a symbolic "cannot decide"
with a numerical zero is reported as *undecided*, never as agreement. A
statement no computation can settle (a stability claim) is a *claim, not
checked mechanically*, with its reasoning, never "agrees".

Modules: ``engine`` (comparison, verdicts, formatting), ``explanations`` (the
one-line explanations and the errata they belong to), ``section2``,
``appendix``, ``linearization`` (Section 3), ``control`` (Sections 4-5.1),
``filtering`` (Section 5.2), ``simulation`` (Section 6), ``measured``
(consequences on the derived model), ``checks`` (all rows), ``report``.

``write_report(out_dir)`` (called by ``python -m derive``) writes
``crosscheck.md`` and ``crosscheck.json``; ``run_checks()`` returns the rows
for tests; ``paper_copy()`` gives a mutable copy of the printed data so a test
can plant an error.
"""

from .appendix import appendix_rows, consequences
from .checks import run_checks
from .engine import (
    AGREES,
    CLAIM,
    DISAGREES,
    NOT_COMPARABLE,
    UNDECIDED,
    Row,
    compare,
    derived_values,
    diagnose,
    fill,
    fmt,
    fmt_signed,
    paper_copy,
    printed_values,
    symbolic_zero,
)
from .report import build_report, render_markdown, summary, write_report
from .section2 import flatness_evidence, minor_conventions, payload_flat_output_checks

__all__ = [
    "AGREES", "CLAIM", "DISAGREES", "NOT_COMPARABLE", "UNDECIDED", "Row", "appendix_rows",
    "build_report", "compare", "consequences", "derived_values", "diagnose", "fill",
    "flatness_evidence", "fmt", "fmt_signed", "minor_conventions", "paper_copy",
    "payload_flat_output_checks", "printed_values", "render_markdown", "run_checks",
    "summary", "symbolic_zero", "write_report",
]
