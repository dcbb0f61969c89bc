"""All rows of the cross-check, section by section."""

from .appendix import appendix_checks, template_rows
from .control import section45_rows
from .engine import _src
from .filtering import hkf_rows
from .linearization import section3_rows
from .section2 import section2_rows
from .simulation import section6_rows


def run_checks(src=None):
    """All checks; ``src`` is the printed data (default: ``derive.paper``).

    Returns a list of ``Row``; a test passes a planted copy (``paper_copy()``).
    """
    src = _src(src)
    rows = []
    rows.extend(section2_rows(src))
    rows.extend(section3_rows(src))
    rows.extend(section45_rows(src))
    rows.extend(hkf_rows(src))
    rows.extend(section6_rows(src))
    rows.extend(appendix_checks(src))
    rows.extend(template_rows(src))
    return rows
