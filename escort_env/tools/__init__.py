"""What a user runs: the ``escort-env`` command (``cli``), closed-loop episodes
(``episode.run_scenario``), the benchmark (``bench``, ``bench_engines``), robustness sweeps
(``robustness``); the figures are drawn by ``escort_env.fronts.render``."""
