"""Plants written by users as expressions: a whitelisted expression language and its analysis.

* :mod:`dynsurf.plants.expr` parses equation strings (``"-a*x1 + x2 + 0.1*sin(x2)"``) with
  :mod:`ast` and a strict whitelist, never executing anything; it emits numba-compilable
  source and sympy expressions.
* :mod:`dynsurf.plants.canonical` derives canonical coordinates by Lie derivatives and checks
  the plant classes of the papers (pure-feedback SISO for P1, MIMO strict-feedback for P2).

Nothing heavy is imported here: import the submodules directly.
"""
