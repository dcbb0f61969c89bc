"""Tables, figures, CSV time series, results.json and report.md for ``crane_ctrl.sim``.

Every number written here comes from a run, except the paper's own Tables I-IV
(``PAPER_TABLES``), which are copied verbatim from the paper and always labelled
"as printed in the paper" (tests/test_sim.py checks them against the paper text).
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import shutil
import struct
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

STATE_LABELS = ("x1", "x2", "x3", "x4", "x5", "x6")
STATE_NAMES = (r"$x_1 = x_R$ [m]", r"$x_2 = \dot x_R$ [m/s]", r"$x_3 = y_R$ [m]",
               r"$x_4 = \dot y_R$ [m/s]", r"$x_5 = \theta$ [rad]", r"$x_6 = \dot\theta$ [rad/s]")
CSV_COLUMNS = (["t"] + [f"x{i}" for i in range(1, 7)] + [f"xhat{i}" for i in range(1, 7)]
               + [f"xd{i}" for i in range(1, 7)] + ["u1", "u2", "uff1", "uff2"])

# The paper's Tables I-IV, copied verbatim from its Section 6 (typos included:
# Table III, test 6, x2 reads "9,9991"). Rows: label, six entries as printed.
_PAPER_I = """test1 0.0015 0.0000 0.0012 0.0000 0.0000 0.0000
test2 0.0015 0.0000 0.0015 0.0000 0.0000 0.0000
test3 0.0012 0.0000 0.0014 0.0000 0.0000 0.0000
test4 0.0022 0.0001 0.0028 0.0002 0.0000 0.0000
test5 0.0004 0.0001 0.0070 0.0002 0.0000 0.0000
test6 0.0020 0.0000 0.0039 0.0002 0.0000 0.0000
test7 0.0025 0.0001 0.0058 0.0002 0.0000 0.0000
test8 0.0040 0.0013 0.0056 0.0006 0.0010 0.0003"""
_PAPER_II = """0% 0.0012 0.0000 0.0012 0.0001 0.0000 0.0000
10% 0.0068 0.0001 0.0088 0.0001 0.0000 0.0000
20% 0.0099 0.0001 0.0121 0.0001 0.0000 0.0000
30% 0.0111 0.0001 0.0131 0.0001 0.0000 0.0000
40% 0.0125 0.0001 0.0126 0.0001 0.0000 0.0000
50% 0.0128 0.0001 0.0113 0.0001 0.0000 0.0000
60% 0.0129 0.0001 0.0004 0.0001 0.0000 0.0000"""
_PAPER_III = """test1 0.0001 0.0009 0.0001 0.0009 0.0000 0.0000
test2 0.0001 0.0010 0.0001 0.0010 0.0000 0.0000
test3 0.0000 0.0008 0.0001 0.0009 0.0000 0.0000
test4 0.0002 0.0001 0.0002 0.0020 0.0000 0.0000
test5 0.0000 0.0003 0.0006 0.0052 0.0000 0.0000
test6 0.0002 9,9991 0.0003 0.0027 0.0000 0.0000
test7 0.0002 0.0002 0.0005 0.0043 0.0000 0.0000
test8 0.0002 0.0001 0.0007 0.0029 0.0000 0.0000"""
_PAPER_IV = """test1 3.5 3.5 2.5 2.5 2.5 2.0
test2 2.5 3.0 3.0 2.5 1.5 3.0
test3 3.5 3.5 3.0 4.0 3.5 2.5
test4 3.5 3.5 2.5 3.5 3.0 1.5
test5 3.5 3.5 3.0 3.0 3.0 1.5
test6 2.5 3.0 3.0 3.5 2.5 1.5
test7 3.5 3.5 3.0 3.5 3.5 1.5
test8 3.5 4.0 3.5 3.5 3.0 2.5"""


def _rows(text):
    return [line.split() for line in text.splitlines()]


PAPER_TABLES = {
    "I": ("Tracking RMSE in the disturbance-free case", _rows(_PAPER_I)),
    "II": ("Tracking RMSE in the case of disturbances (Delta a % in the cart mass M)",
           _rows(_PAPER_II)),
    "III": ("RMSE of state estimates provided by the HKF", _rows(_PAPER_III)),
    "IV": ("Convergence times T_s (sec) of the state variables", _rows(_PAPER_IV)),
}


@dataclass
class Table:
    """A titled table of strings: ``header`` (list) and ``rows`` (list of lists)."""

    title: str
    header: list
    rows: list
    note: str = ""

    def as_dict(self) -> dict:
        """title, header and rows: the JSON form of results.json / tables.json."""
        return {"title": self.title, "header": self.header, "rows": self.rows}

    def markdown(self) -> str:
        """The table as GitHub markdown."""
        lines = [f"**{self.title}**", "", "| " + " | ".join(self.header) + " |",
                 "|" + "|".join("---" for _ in self.header) + "|"]
        lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in self.rows]
        if self.note:
            lines += ["", self.note]
        return "\n".join(lines)

    def text(self) -> str:
        """The table as aligned plain text (the console)."""
        cols = [self.header] + [[str(c) for c in r] for r in self.rows]
        widths = [max(len(r[i]) for r in cols) for i in range(len(self.header))]
        fmt = "  ".join(f"{{:<{w}}}" if i == 0 else f"{{:>{w}}}" for i, w in enumerate(widths))
        lines = [self.title, fmt.format(*self.header)]
        lines.append("-" * len(lines[-1]))
        lines += [fmt.format(*r) for r in cols[1:]]
        return "\n".join(lines)


def fmt_num(v, digits=4) -> str:
    """Fixed-point number; 'n/c' (not converged) for nan/None."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/c"
    return f"{v:.{digits}f}"


def metric_table(title, label, records, key, digits=4, note="", row_label=None):
    """One row per record: ``record[key]`` (6 values) formatted."""
    rows = [[row_label(r) if row_label else r["name"]] + [fmt_num(v, digits) for v in r[key]]
            for r in records]
    return Table(title, [label] + [f"{key_label(key)} {s}" for s in STATE_LABELS], rows, note)


def key_label(key):
    """The row label of a record in a metric table."""
    return {"rmse": "RMSE", "estimation_rmse": "RMSE est", "convergence_times": "Ts"}.get(key, key)


def paper_table(name) -> Table:
    """One of the paper's Tables I-IV as printed (labelled so)."""
    title, rows = PAPER_TABLES[name]
    first = "Delta a" if name == "II" else "test"
    label = "Ts" if name == "IV" else "RMSE"
    return Table(f"Table {name} as printed in the paper: {title}",
                 [first] + [f"{label} {s}" for s in STATE_LABELS], rows)


# -- files ----------------------------------------------------------------------

def write_csv(run, path: Path) -> None:
    """Time series of one run: t, x1..6, xhat1..6, xd1..6, u1, u2, uff1, uff2 (SI units)."""
    data = np.column_stack([run.t, run.x, run.x_hat, run.x_d, run.u, run.u_ff])
    # What csv.writer writes (repr of each float, "\r\n" line ends), a third faster
    lines = [",".join(CSV_COLUMNS)] + [",".join(map(repr, row)) for row in data.tolist()]
    with open(path, "w", newline="") as fh:
        fh.write("\r\n".join(lines) + "\r\n")


def read_csv(path: Path) -> dict:
    """Column name -> (N,) array (inverse of :func:`write_csv`)."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    arr = np.array(rows[1:], dtype=float)
    return {name: arr[:, i] for i, name in enumerate(rows[0])}


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        return None if not math.isfinite(float(obj)) else float(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def write_json(data: dict, path: Path) -> None:
    """JSON with nan/inf written as null (strict JSON)."""
    path.write_text(json.dumps(_jsonable(data), indent=1, allow_nan=False) + "\n")


# -- figures ----------------------------------------------------------------------
#
# Figures are drawn on a bare ``matplotlib.figure.Figure`` (no pyplot: no figure
# manager, no GUI backend; savefig picks Agg for .png) with fixed margins instead of
# ``tight_layout`` (which draws the whole figure once more to measure it: ~40 % of a
# figure's time). Every PNG carries a key (:func:`figure_key`: the plotted data, the
# title, this module's source and the matplotlib version) in a text chunk; a figure
# whose key equals the one of the same file in the previous report is copied from it
# instead of drawn (:func:`cached_figure`), which gives the same bytes (Agg output
# is deterministic; tests/test_sim.py renders one figure twice and compares).

#: PNG text-chunk keyword holding a figure's key.
FIGURE_KEY = "crane-hinf-figure-key"
_DPI = 90


def _figure(figsize):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    # its own Agg canvas: savefig then keeps one renderer for the figure, and with it the
    # text-metric and mathtext caches (keyed by the renderer), instead of a new canvas
    # and renderer per savefig
    FigureCanvasAgg(fig)
    return fig


@lru_cache(maxsize=1)
def _renderer_id() -> bytes:
    """What else decides a figure's pixels: this module's source and matplotlib's
    version (read from its metadata: importing matplotlib costs ~1 s)."""
    from importlib.metadata import version

    return Path(__file__).read_bytes() + version("matplotlib").encode()


def figure_key(kind: str, *parts) -> str:
    """sha256 over the figure kind, ``parts`` (arrays by dtype, shape and bytes;
    anything else by repr) and :func:`_renderer_id`."""
    h = hashlib.sha256(_renderer_id())
    h.update(kind.encode())
    for part in parts:
        if isinstance(part, np.ndarray):
            arr = np.ascontiguousarray(part)
            h.update(f"{arr.dtype.str}{arr.shape}".encode())
            h.update(arr.tobytes())
        else:
            h.update(repr(part).encode())
    return h.hexdigest()


def png_text(path: Path) -> dict:
    """The tEXt chunks of a PNG file before its image data ({} if unreadable)."""
    try:
        with open(path, "rb") as fh:
            if fh.read(8) != b"\x89PNG\r\n\x1a\n":
                return {}
            out = {}
            while True:
                head = fh.read(8)
                if len(head) < 8:
                    return out
                length, ctype = struct.unpack(">I4s", head)
                if ctype in (b"IDAT", b"IEND"):
                    return out
                data = fh.read(length)
                fh.read(4)  # CRC
                if ctype == b"tEXt" and b"\0" in data:
                    k, v = data.split(b"\0", 1)
                    out[k.decode("latin-1")] = v.decode("latin-1")
    except OSError:
        return {}


def _save(fig, path: Path, key: str | None) -> None:
    fig.savefig(path, dpi=_DPI, metadata=None if key is None else {FIGURE_KEY: key})


def cached_figure(path: Path, key: str, previous: Path | None, draw) -> bool:
    """Write the figure ``path``: a copy of ``previous / path.name`` when that PNG
    carries ``key``, else ``draw(path, key)``. Returns True if it was copied."""
    if previous is not None:
        old = Path(previous) / Path(path).name
        if png_text(old).get(FIGURE_KEY) == key:
            try:
                shutil.copyfile(old, path)
                return True
            except OSError:
                pass  # unreadable or vanished: draw it
    draw(path, key)
    return False


def states_key(run, title: str) -> str:
    """The key of :func:`plot_states` for this run and title."""
    return figure_key("states", run.t, run.x, run.x_d, run.x_hat, title)


#: The figures of plot_states / plot_inputs_errors drawn so far in this process, by
#: layout: each later figure of the same layout sets the data and title of the same axes
#: and lines and draws again, instead of building axes, ticks and legends anew (2.2x
#: faster for the 8 state figures, 5.6 -> 2.5 s CPU, 2026-12-17). A figure's PNG bytes do
#: not depend on what the process drew before: they equal the same figure drawn on a new
#: layout (tests/test_sim.py draws a sequence both ways and compares).
_LAYOUTS: dict = {}


def _refresh(axes, lines, t, ys) -> None:
    """Set each line's data and rescale its axes as ``Axes.plot`` would have."""
    for line, y in zip(lines, ys):
        line.set_data(t, y)
    for ax in axes:
        ax.relim()
        ax.autoscale_view()


def plot_states(run, path: Path, title: str, key: str | None = None) -> None:
    """Figure 1 of a scenario: x1..x6 (blue), setpoints (red), estimates (green);
    ``key`` (see :func:`figure_key`) is stored in the PNG."""
    layout = _LAYOUTS.get("states")
    if layout is None:
        fig = _figure((10, 8))
        axes = fig.subplots(3, 2, sharex=True)
        lines = []
        for i, ax in enumerate(axes.T.ravel()):
            lines += [ax.plot([], [], color="tab:blue", label="true")[0],
                      ax.plot([], [], color="tab:red", ls="--", label="setpoint")[0],
                      ax.plot([], [], color="tab:green", lw=0.8, label="estimate")[0]]
            ax.set_ylabel(STATE_NAMES[i])
            ax.grid(alpha=0.3)
        for ax in axes[-1]:
            ax.set_xlabel("time t [s]")
        axes[0, 0].legend(loc="best", fontsize=8)
        sup = fig.suptitle("", fontsize=11)
        # the margins tight_layout chose for these figures, with room for wider tick labels
        fig.subplots_adjust(left=0.09, right=0.985, bottom=0.075, top=0.915, wspace=0.27,
                            hspace=0.12)
        layout = _LAYOUTS["states"] = (fig, list(axes.T.ravel()), lines, sup)
    fig, axes, lines, sup = layout
    ys = [y for i in range(6) for y in (run.x[:, i], run.x_d[:, i], run.x_hat[:, i])]
    _refresh(axes, lines, run.t, ys)
    sup.set_text(f"{title}\nstates (blue), setpoints (red), estimates (green)")
    _save(fig, path, key)


def inputs_errors_key(run, title: str, geom=None) -> str:
    """The key of :func:`plot_inputs_errors` for this run, title and geometry."""
    return figure_key("inputs_errors", run.t, run.u, run.u_ff, run.x, run.x_d, title, geom)


def plot_inputs_errors(run, path: Path, title: str, *, geom=None, key: str | None = None) -> None:
    """Figure 2 of a scenario: inputs u1, u2 (and feedforward), the cable
    tensions that produce them (with geom: limits T_min, T_max), errors e1, e3, e5;
    ``key`` (see :func:`figure_key`) is stored in the PNG."""
    ys = [run.u[:, 0], run.u_ff[:, 0], run.u[:, 1], run.u_ff[:, 1]]
    limits = ()
    if geom is not None:
        from .cables import tensions

        T1, T2 = tensions(run.x[:, 0], run.x[:, 2], run.u, geom)
        ys += [T1, T2]
        # a limit line only where the tensions come near it (within 20 %)
        limits = tuple((lim, name) for lim, name in ((geom.T_min, "$T_{min}$ (slack)"),
                                                     (geom.T_max, "$T_{max}$"))
                       if lim <= 1.2 * max(np.max(T1), np.max(T2)))
    e = run.x - run.x_d
    ys += [e[:, 0], e[:, 2], e[:, 4]]
    layout_key = ("inputs_errors", geom is not None, limits)
    layout = _LAYOUTS.get(layout_key)
    if layout is None:
        layout = _LAYOUTS[layout_key] = _inputs_errors_layout(geom is not None, limits)
    fig, axes, lines, sup = layout
    _refresh(axes, lines, run.t, ys)
    sup.set_text(f"{title}\ncontrol inputs, cable tensions and tracking errors")
    _save(fig, path, key)


def _inputs_errors_layout(with_tensions: bool, limits: tuple) -> tuple:
    """The figure of :func:`plot_inputs_errors` without data: (fig, axes, lines in the
    order of its data, suptitle); ``limits``: the (tension, label) lines drawn."""
    n = 4 if with_tensions else 3
    height = 2.6 * n + 0.4
    fig = _figure((9, height))
    axes = fig.subplots(n, 1, sharex=True)
    ax = axes[0]
    lines = []
    for j, c in ((0, "tab:blue"), (1, "tab:orange")):
        lines += [ax.plot([], [], color=c, label=f"$u_{j + 1} = F_{j + 1}$")[0],
                  ax.plot([], [], color=c, ls=":", lw=1,
                          label=f"feedforward $u_{{ff,{j + 1}}}$")[0]]
    ax.set_ylabel("input force [N]")
    ax.legend(loc="best", fontsize=8)
    if with_tensions:
        ax = axes[1]
        lines += [ax.plot([], [], label="$T_1$ (left cable)")[0],
                  ax.plot([], [], label="$T_2$ (right cable)")[0]]
        for lim, name in limits:
            ax.axhline(lim, color="k", ls="--", lw=0.8, label=name)
        ax.set_ylabel("cable tension [N]")
        ax.legend(loc="best", fontsize=8)
    lines += [axes[-2].plot([], [], label="$e_1 = x_R - x_{R,d}$")[0],
              axes[-2].plot([], [], label="$e_3 = y_R - y_{R,d}$")[0]]
    axes[-2].set_ylabel("position error [m]")
    axes[-2].legend(loc="best", fontsize=8)
    lines.append(axes[-1].plot([], [], color="tab:green",
                               label=r"$e_5 = \theta - \theta_d$")[0])
    axes[-1].set_ylabel("angle error [rad]")
    axes[-1].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("time t [s]")
    for a in axes:
        a.grid(alpha=0.3)
    sup = fig.suptitle("", fontsize=11)
    # tight_layout's margins for these figures, in inches (0.58 below, 0.67 above)
    fig.subplots_adjust(left=0.09, right=0.983, bottom=0.6 / height, top=1 - 0.7 / height,
                        hspace=0.12)
    return fig, list(axes), lines, sup


def workspace_key(params, geom, scenarios) -> str:
    """The key of :func:`plot_workspace` for these inputs."""
    return figure_key("workspace", params, geom, list(scenarios))


def plot_workspace(params, geom, scenarios, path: Path, key: str | None = None) -> None:
    """The static wrench-feasible workspace (gravity held with T_min <= T_i <=
    T_max) with the winches and every scenario's start and target; ``key`` (see
    :func:`figure_key`) is stored in the PNG."""
    from .cables import workspace_grid

    xs = np.linspace(min(geom.x_a, geom.x_b) - 0.5, max(geom.x_a, geom.x_b) + 0.5, 161)
    ys = np.linspace(-1.0, max(geom.y_a, geom.y_b) + 0.3, 141)
    mask = workspace_grid(params, geom, xs, ys)
    fig = _figure((7, 5.5))
    ax = fig.subplots()
    ax.contourf(xs, ys, mask.astype(float), levels=[0.5, 1.5], colors=["#d8ecd8"])
    ax.contour(xs, ys, mask.astype(float), levels=[0.5], colors=["tab:green"], linewidths=1)
    ax.plot([geom.x_a, geom.x_b], [geom.y_a, geom.y_b], "ks", label="winches")
    for k, sc in enumerate(scenarios):
        c = f"C{k % 10}"
        ax.annotate("", xy=sc.target, xytext=sc.start,
                    arrowprops=dict(arrowstyle="->", color=c, lw=1.2))
        ax.plot(*sc.start, "o", color=c, ms=4)
        ax.plot(*sc.target, "*", color=c, ms=9, label=sc.name)
    ax.set_xlabel("cart position $x_R$ [m]")
    ax.set_ylabel("cart position $y_R$ [m] (up)")
    ax.set_title(f"static workspace (green): gravity held with {geom.T_min:g} N <= T_i <= "
                 f"{geom.T_max:g} N", fontsize=10)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower left", fontsize=7, ncol=2)
    fig.tight_layout()  # one figure per report (and cached): the aspect needs the measure
    _save(fig, path, key)


#: point (1) of :func:`differences` per planner.reference
_SETPOINTS = {
    "mintime": """(1) The setpoints differ: the
paper does not give its eight setpoints, so ours are the scenarios of
`crane_ctrl/data/scenarios.toml` (moves of 0.3-2 m), each tracked along its
minimum-time planned move (`planner.reference = "mintime"`, the default): a
smooth reference, as the paper's near-zero RMSE values suggest. With
`--reference step` the setpoint jumps at t = 0 and an RMSE over the step
response is dominated by the transient, which scales with the step size (Table
S puts the settling of both side by side).""",
    "step": """(1) The setpoints differ: the
paper does not give its eight setpoints, so ours are the scenarios of
`crane_ctrl/data/scenarios.toml` (steps of 0.3-2 m applied at t = 0,
`planner.reference = "step"`), and an RMSE over a step response is dominated by
the transient, which scales with the step size; the paper's near-zero RMSE
values suggest much smaller or smooth setpoints (the default reference, the
minimum-time planned move, is one).""",
}


def differences(reference: str) -> str:
    """The report's paragraph on why our numbers differ from the paper's, for the
    main runs' ``planner.reference``."""
    return _DIFFERENCES.replace("{setpoints}", _SETPOINTS[reference])


_DIFFERENCES = """\
**Why our numbers differ from the paper's.** {setpoints} (2) The model is corrected:
the paper's Eq 20 drops gravity from the y equation (and has further typos, see
`generated/crosscheck.md`), while our plant and controller use the derived
Lagrangian model in which holding the cart takes u2 = (M + m) g. (3) Feedforward:
with the printed law u = -K e the gravity term would leave a steady-state error in
y_R; we add the reference's input u_ff (`--feedforward none` reproduces the printed
law). (4) Convergence times use the 2 % band of `crane_ctrl.loop.convergence_times`
(floored at 1 mm, 2 cm/s, 2 mrad, 0.05 rad/s, above the jitter that the measurement
noise leaves in the closed loop); the paper does not define its criterion. (5)
Tuning Q, r, rho and the filter settings are ours; the paper does not print them.
Our default rho = 10: at rho = 4 Eq 49 has no valid solution along several of our 8
step responses (with L = I the bound grows without limit as the support force u2
goes to 0)."""
