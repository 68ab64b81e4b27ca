"""Simulator throughput at several batch sizes: ``python benchmarks/bench_sim.py [B ...]``.

The same as ``escort-env bench`` (and ``make bench``); see ``escort_env/tools/bench.py``.
"""

import sys

from baselines import make_expert
from escort_env.tools.bench import main

if __name__ == "__main__":
    sizes = [int(a) for a in sys.argv[1:]] or [1, 16, 256, 1024, 4096]
    main(sizes, min_time=1.0, json_path=None, make_expert=make_expert)
