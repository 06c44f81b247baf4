#!/usr/bin/env python
"""``wbc bench --fuzz`` without the console script: ``python tools/fuzz_qp.py [--n N] [--seed S]``.

The solve time of ``QPController`` and ``ContactQPController`` on random, extreme and hostile
finite inputs (:mod:`wbc.bench.fuzz` says which); ``--n`` inputs per case (default 100 000), any
other option is passed to ``wbc bench`` (``--fuzz-cases``, ``--json``, ``--fuzz-replay``, …).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from wbc.bench.app import main  # noqa: E402


def _argv(argv: list[str]) -> list[str]:
    out = ["--fuzz"]
    if "--n" in argv:
        i = argv.index("--n")
        out.append(argv[i + 1])
        argv = argv[:i] + argv[i + 2 :]
    return out + argv


if __name__ == "__main__":
    sys.exit(main(_argv(sys.argv[1:])))
