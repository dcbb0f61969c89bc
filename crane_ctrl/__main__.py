"""``python -m crane_ctrl [COMMAND] [ARGS]``: the package's commands in one place.

Without a command (or with ``--help``) it lists them; ``python -m crane_ctrl sim
--only s1_right`` is ``python -m crane_ctrl.sim --only s1_right`` (the console
scripts are crane-sim, crane-sweep, crane-compare, crane-bench).
"""

import importlib
import sys

from . import __version__
from .settings import did_you_mean

#: command -> (module with main(argv), one line of help)
COMMANDS = {
    "sim": ("crane_ctrl.sim", "the paper's experiments: Tables I-IV, figures, report"),
    "sweep": ("crane_ctrl.sweep", "grid / Monte Carlo sweeps of closed-loop runs"),
    "compare": ("crane_ctrl.compare", "H-infinity vs LQR vs nonlinear MPC, measured"),
    "bench": ("crane_ctrl.bench", "timing benchmark of the control-step paths"),
}


def usage() -> str:
    """The command list."""
    lines = [f"usage: python -m crane_ctrl COMMAND [ARGS]   (crane-hinf {__version__})", "",
             "commands:"]
    lines += [f"  {name:8s} {text}" for name, (_, text) in COMMANDS.items()]
    lines += ["", "python -m crane_ctrl COMMAND --help  shows a command's options."]
    return "\n".join(lines)


def main(argv=None) -> int:
    """Dispatch to a command's ``main(argv)``; returns its exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(usage())
        return 0
    if argv[0] == "--version":
        print(f"crane-hinf {__version__}")
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        raise SystemExit(f"error: unknown command {name!r}{did_you_mean(name, COMMANDS)}; "
                         f"commands: {', '.join(COMMANDS)}")
    # the command's module only when asked for (bench pins BLAS threads before NumPy)
    module = importlib.import_module(COMMANDS[name][0])
    return module.main(rest)


if __name__ == "__main__":
    raise SystemExit(main())
