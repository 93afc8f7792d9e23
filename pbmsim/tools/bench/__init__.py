"""Work-precision benchmarks (``pbmsim bench``): error against cost for every solver.

* ``problems`` — the built-in reference problems (scene text + exact or reference answer), and a
  user's scene with a tight DOP853 reference;
* ``sweep`` — runs each problem × solver over dt = T/2^k (or rtol for adaptive solvers) and
  measures errors, force evaluations and wall time;
* ``report`` — the CSV, the text/Markdown tables and the "cost to reach an error" summary.

The method follows HARD_CASES §4 (SciML's WorkPrecisionSet conventions).
"""
