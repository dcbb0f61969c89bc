"""``python -m benchmarks.bench``: crane_ctrl.bench with the naive SymPy baseline (make bench)."""

import sys

from crane_ctrl import bench  # first: it pins BLAS to one thread before NumPy loads

from .naive import naive_linearizer

if __name__ == "__main__":
    raise SystemExit(bench.main(sys.argv[1:], naive_linearizer=naive_linearizer))
