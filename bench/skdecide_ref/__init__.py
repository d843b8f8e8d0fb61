"""scikit-decide reference solver for ``bench/ssp.py`` (LRTDP on PPDDL via plado).

Run one problem in its own process (what the benchmark does)::

    PYTHONPATH=bench .venv/bin/python -m skdecide_ref DOMAIN.pddl PROBLEM.pddl --json

With ``--json`` the last stdout line is a JSON object with the same core keys as
``stamp ssp --json`` (``goal_probability``, ``expected_cost``, ``states_expanded``,
``time_s``, ``policy_size``) plus LRTDP-specific extras.
"""
