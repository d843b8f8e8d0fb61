"""The manipulation toolkit every arm domain builds on (worker side: PyBullet and OMPL).

- :mod:`.poses`: pose algebra (compose, invert, shift, frames from axes);
- :mod:`.arm`: one problem's arm in its world: collision checkers, IK, planned and straight
  motions checked at the validator's resolution, Cartesian moves, and the movable bodies in the
  way of a motion (for failure facts);
- :mod:`.grasps`: grasp generators for cylinders (cans, glasses) and boxes (planks, plates,
  trays);
- :mod:`.placements`: placement generators: anywhere in a region, at a target pose within a
  tolerance, into slots;
- :mod:`.pick_place`: the pick and place refiners built on them, with ``grasps=`` and
  ``placements=`` hooks for a domain's own generators (and what rests on a picked object, a
  glass on a tray, riding along);
- :mod:`.drive`: a mobile arm's base driven between poses with the arm tucked.
"""
