"""Likelihood models, one module per model (DESIGN.md §7-§9).

Each module owns its measurement function, its log-likelihood with gradient and
Hessian, its seeded generator and its wire rows; the algorithms and the nodes ask a
model, never ``if model == ...``.
"""
