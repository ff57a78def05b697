"""calgraph estimation: factor-graph estimators, the shared state, the Rerun sink and the CLI.

Importing this package is cheap; the heavy modules (gtsam, casadi, rerun) are
imported by the submodules that need them.
"""
