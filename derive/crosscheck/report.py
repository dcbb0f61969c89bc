"""The report: rows grouped by paper section, errata, measured consequences."""

import json
from pathlib import Path

from .appendix import consequences
from .checks import run_checks
from .engine import (
    AGREES,
    CLAIM,
    DISAGREES,
    N_POINTS,
    NOT_COMPARABLE,
    RTOL,
    SEED,
    UNDECIDED,
    _relation,
)
from .explanations import ERRATA
from .measured import (
    gain_readings,
    hkf_readings,
    omega_e,
    public,
    ranks_at_hover,
    remark1_terms,
    sag,
)
from .section2 import flatness_evidence, minor_conventions, payload_flat_output_checks

# ----------------------------------------------------------------------------------
# Report
# ----------------------------------------------------------------------------------

def summary(rows):
    counts = {v: 0 for v in (AGREES, DISAGREES, CLAIM, NOT_COMPARABLE, UNDECIDED)}
    for r in rows:
        counts[r.verdict] += 1
    return counts


def _eq_sort_key(eq):
    head = eq.split()[0]
    if head.startswith("App"):
        return (2, 0.0, eq)
    try:
        return (0 if float(head) < 70 else 1, float(head), eq)
    except ValueError:
        return (1, 999.0, eq)


SECTIONS = ("2", "3", "4", "5", "6", "Appendix")
_DEFAULT = {AGREES: "equal: the difference is 0 symbolically and at the seeded points",
            NOT_COMPARABLE: "definition or notation", UNDECIDED: "symbolic test undecided"}


def section_of(eq):
    """Paper section of a row label ("13", "2.2 (text)", "App (partials)", "Table II", ...)."""
    head = eq.split()[0]
    if head.startswith("App"):
        return "Appendix"
    if head.startswith("Table") or (head == "6" and "(text)" in eq):
        return "6"
    if len(head) == 3 and head[1] == ".":  # a section number: 2.1, 2.2, 4.1, 4.3, 5.1, 5.2
        return head[0]
    if head in ("2", "3", "4", "5") and "(text)" in eq:  # text of a section, not Eqs 2-5
        return head
    v = int(head.split("-")[0])
    for last, sec in ((31, "2"), (37, "3"), (50, "4"), (71, "5")):
        if v <= last:
            return sec
    return "Appendix"


def errata_with_rows(rows):
    """ERRATA with the disagreeing rows each one explains (by equation label)."""
    out = []
    for er in ERRATA:
        hits = [r for r in rows if r.verdict == DISAGREES and r.eq in er["rows"]]
        out.append(dict(er, n_rows=len(hits)))
    return out


def build_report():
    rows = sorted(run_checks(), key=lambda r: (_eq_sort_key(r.eq), r.quantity, r.against))
    dicts = []
    for r in rows:
        d = r.as_dict()
        d["section"] = section_of(r.eq)
        if not d["explanation"]:
            measured = r.verdict == AGREES and r.diagnosis  # decided by a measurement
            d["explanation"] = ("holds: the evidence is in the parentheses" if measured
                                else _DEFAULT.get(r.verdict, ""))
        dicts.append(d)
    covered = {e for er in ERRATA for e in er["rows"]}
    orphans = sorted({r.eq for r in rows if r.verdict == DISAGREES} - covered)
    return {
        "title": "Paper (Sections 2-6 and Appendix) cross-checked against the derived model",
        "method": (f"symbolic reduction of printed - reference (rational in sin x5, cos x5, "
                   f"reduced mod sin^2 + cos^2 - 1; matrix identities of Sections 3-5 with "
                   f"explicit matrices of symbols), confirmed at {N_POINTS} seeded random "
                   f"points (seed {SEED}, rtol {RTOL:g}); 'undecided' is not agreement; a "
                   f"statement no computation settles is a '{CLAIM}'"),
        "summary": summary(rows),
        "summary_by_section": {s: summary([r for r in rows if section_of(r.eq) == s])
                               for s in SECTIONS},
        "rows": dicts,
        "errata": errata_with_rows(rows),
        "disagreements_without_erratum": orphans,
        "minor_conventions": minor_conventions(),
        "consequences": consequences(),
        "measured": {"gains": public(gain_readings()), "sag": public(sag()),
                     "omega_e": public(omega_e()), "remark1": public(remark1_terms()),
                     "hkf": public(hkf_readings()), "ranks": public(ranks_at_hover())},
        "flatness_evidence": _json_clean(flatness_evidence()),
        "payload_flat_output": payload_flat_output_checks(),
    }


def _json_clean(obj):
    if isinstance(obj, dict):
        return {k: _json_clean(v) for k, v in obj.items() if k != "theta_span"}
    return obj


def _md_cell(s):
    return str(s).replace("|", "\\|").replace("\n", " ")


def render_markdown(rep):
    L = ["<!-- GENERATED FILE - DO NOT EDIT. Made by `python -m derive` (make derive) from "
         "derive/crosscheck/ and derive/paper.py. -->", "", f"# {rep['title']}", "",
         rep["method"] + ".", "", "## Summary", ""]
    for k, v in rep["summary"].items():
        L.append(f"- {k}: {v}")
    L += ["", "Distinct errata: " + str(len(rep["errata"])) + " (below, with their upstream "
          "causes); rows are many more because a formula inherits its ingredients' errors.",
          ""]
    L += ["## Errata (distinct), by section", "",
          "| id | section | where | what | upstream | disagreeing rows | measured |",
          "|---|---|---|---|---|---|---|"]
    for er in rep["errata"]:
        L.append("| " + " | ".join(_md_cell(c) for c in (
            er["id"], er["section"], er["where"], er["what"], ", ".join(er["upstream"]) or "-",
            er["n_rows"], er.get("measured", "-"))) + " |")
    orphans = rep["disagreements_without_erratum"]
    L += ["", f"Disagreeing rows without an erratum: {orphans or 'none'}", ""]
    L += _measured_md(rep["measured"])
    for sec in SECTIONS:
        L += ["", f"## Section {sec}" if sec != "Appendix" else "## Appendix", ""]
        L.append(", ".join(f"{k}: {v}" for k, v in rep["summary_by_section"][sec].items()))
        L += ["", "| Eq | quantity | against | verdict | explanation | printed | reference |",
              "|---|---|---|---|---|---|---|"]
        for r in [r for r in rep["rows"] if r["section"] == sec]:
            _row_md(L, r)
    mc = rep["minor_conventions"]
    return _tail_md(L, rep, mc)


def _row_md(L, r):
    """Append one table row for report row ``r`` to the lines ``L``."""
    expl = r["explanation"]
    if r["diagnosis"]:
        expl = (expl + " — " if expl else "") + f"({r['diagnosis']})"
    printed, ref = r["printed"], r["reference"]
    if r["entries"]:
        printed = "; ".join(f"[{e[0]}] {e[1]}" for e in r["entries"][:3])
        ref = "; ".join(f"[{e[0]}] {e[2]}" for e in r["entries"][:3])
    L.append("| " + " | ".join(_md_cell(c) for c in (
        r["eq"], r["quantity"], r["against"], r["verdict"], expl, printed, ref)) + " |")


def _measured_md(ms):
    L = ["## Measured consequences on the derived model", "",
         "Hover linearisation of the derived model (M = m = 1, L3 = 0.5, g = 10); "
         "tuning Q = diag(20, 1, 20, 1, 5, 0.5), r = 0.05, rho = 10, L = I (the project's "
         "defaults; the paper gives none).", ""]
    for key, title in (("gains", "Eqs 48-49: gain readings (closed-loop eigenvalues at hover)"),
                       ("sag", "Eq 43 / Eq 48: u = -K e without feedforward, steady error"),
                       ("omega_e", "Omega_e after Eq 69"),
                       ("remark1", "Remark 1: the affine term"),
                       ("hkf", "Eq 71 as printed vs with the affine term (linear simulation)"),
                       ("ranks", "Controllability and observability at hover")):
        L += [f"### {title}", ""]
        for k, v in ms[key].items():
            L.append(f"- {k}: {v}")
        L.append("")
    return L


def _tail_md(L, rep, mc):
    L += ["", "## Convention of the M_ij in Eq 22", ""]
    for k, v in mc.items():
        L.append(f"- {k}: {v if isinstance(v, bool) else ', '.join(v) or '(none)'}")
    L += ["", "The printed M_ij are the unsigned minors (delete row i, column j); Eq 22 puts "
          "the cofactor signs in the matrix. Eq 22 writes M_ij where the adjugate has M_ji, "
          "which is harmless because M(q) is symmetric (M_ij = M_ji for the true minors).", ""]
    L += ["## Consequences (nominal M = 1, m = 1, L3 = 0.5, g = 10)", ""]
    for case, res in rep["consequences"].items():
        L.append(f"### {case}")
        L.append("")
        for k, v in res.items():
            if isinstance(v, dict):
                L.append(f"- {k}: max |diff| {_relation(v['max_abs_diff'])} at {v['at']} "
                         f"(paper {v['paper']}, derived {v['derived']})")
            else:
                L.append(f"- {k}: [{', '.join(v)}]")
        L.append("")
    fe = rep["flatness_evidence"]
    L += ["## Eq 16 along a trajectory of the derived model", ""]
    for k, v in fe["eq16_trajectory"].items():
        L.append(f"- {k}: {v}")
    L += ["", "## Section 2.2 flat output (x_R, y_R): counterexample", ""]
    for k, v in fe["rest_with_swing"].items():
        L.append(f"- {k}: {v}")
    L += ["", "The cart stays at rest (Y(t) constant) while theta swings: the same Y(t) "
          "belongs to the motion with theta = 0, so theta is not a function of Y and its "
          "derivatives, and atan(ydot/xdot) is 0/0.", "",
          "## Correct flat output: payload position (derive/flatness.py)", ""]
    for k, v in rep["payload_flat_output"].items():
        L.append(f"- {k}: {v}")
    L.append("")
    return "\n".join(L)


def write_report(out_dir: Path):
    """Write crosscheck.md and crosscheck.json into ``out_dir`` (deterministic)."""
    out_dir = Path(out_dir)
    rep = build_report()
    (out_dir / "crosscheck.json").write_text(json.dumps(rep, indent=2, sort_keys=True) + "\n")
    (out_dir / "crosscheck.md").write_text(render_markdown(rep))
