"""Makes this folder's helper modules (``test_trials``, ``handeye_sim``) importable from its sub-folders.

pytest (default "prepend" import mode) puts the folder of each conftest.py on ``sys.path`` before it
collects the tests below it, so ``tests/estimation/batch/`` can ``from test_trials import ...``.
"""
