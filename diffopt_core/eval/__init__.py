"""Evaluation: metrics (`metrics`, `protocols`, `plausibility`), the synthetic scenario generator (`scenario`)
and the benchmark runner (`bench`, `score`, `tables`, `cli`: `diffopt bench`, `diffopt scenario`).
See docs/benchmarks.md."""
