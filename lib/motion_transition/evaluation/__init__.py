"""Measuring: the transition metrics (:mod:`.metrics`), the benchmark of windows, baselines and
scores (:mod:`.benchmark`), the paper's robustness experiments (:mod:`.experiments`) and the
manifold's own evaluation (:mod:`.manifold`). Sits above inference (a trained sampler is one
of the benchmark's methods)."""
