"""What coordinator and workers share: PPDDL front end, grounding, policy trees, wire types.

Imports nothing from ``coordinator``, ``workers`` or ``domains`` and never imports PyBullet or OMPL.
"""
