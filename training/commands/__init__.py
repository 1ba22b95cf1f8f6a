"""The ``swarm-env`` commands that live in ``training``: argument parsing and ``main`` only.

``swarm_env.cli`` dispatches to these modules by name (``run``, ``train``, ``evaluate``,
``bench``, ``leaderboard``); the work they start is in the other subpackages.
"""
