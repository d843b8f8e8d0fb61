"""The abstract model of one cluttered-table instance: its symbols, its PPDDL, its named outcomes.

Plain data and pure functions (no PyBullet): the coordinator builds a :class:`Model` through
``domains.cluttered_table.build_instance`` and names every ground action's outcomes with it
(:func:`outcomes`); the workers get those outcomes with each job step, and the target's grasp
sectors in the refiners' parameters.

Two tasks share the domain file: **pick** (hold the target; :meth:`Model.make`) and **clear**
(take the cans :attr:`Model.clear` off the table, set aside or, when crushed, in the bin, and end
with the hand empty; :meth:`Model.make_clear`). A place adds ``(cleared ?c)`` and a pick deletes
it, so the clear goal ``(and (handempty) (cleared c) ...)`` is positive.

Symbols (the refiners only care about argument roles, plus the grasp headings of
:attr:`Model.sectors`):

- every can ``c`` other than the target has one grasp ``grasp_c`` and one pick trajectory
  ``traj_pick_c`` (any grasp the pick refiner finds), and place trajectories ``traj_side_c``
  (to ``pose_side``) and ``traj_bin_c`` (to ``pose_bin``);
- the target (pick task only) has one grasp and one pick trajectory per **heading sector**:
  ``grasp_target_0`` / ``traj_pick_target_0`` stand for top grasps whose fingers close along a
  heading in [0, 60) degrees (modulo 180), ``..._60`` for [60, 120), ``..._120`` for
  [120, 180). A neighbour blocks the headings pointing at it, so each sector has its own
  obstructers;
- poses ``pose_side`` (the side area) and ``pose_bin`` (the bin) are constants of the domain.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources

from common.pick_place import PICK, PLACE
from common.refinement import ActionRef, Effect, GroundOutcome

SIDE = "pose_side"
"""Pose symbol of the side area (a can set aside)."""
BIN = "pose_bin"
"""Pose symbol of the bin (``common.pick_place`` maps it to the bin region)."""
SECTOR_WIDTH = 60
"""Degrees of finger-closing heading (modulo 180) one target trajectory stands for."""
PICK_COST, SIDE_COST, BIN_COST = 1, 1, 3
"""Action costs of the PPDDL (``increase (total-cost)``): a pick, a place at the side, a place in
the bin."""
_CRUSH_TEXT = "(probabilistic 0.5 (crushed ?c))"
"""The crush effect as the packaged domain file writes it (probability 0.5)."""


def probability_text(p: float) -> str:
    """``p`` as the PPDDL writes it: at most 6 decimals (the instance uses ``float`` of it)."""
    text = f"{p:.6f}".rstrip("0").rstrip(".")
    if not 0.0 < float(text) < 1.0:
        raise ValueError(f"a crush probability must be in (0, 1) to 6 decimals, not {p}")
    return text


def domain_pddl(crush_probability: float) -> str:
    """The domain's PPDDL (``cluttered_table.pddl``) with the instance's crush probability."""
    text = resources.files(__package__).joinpath("cluttered_table.pddl").read_text("utf-8")
    if text.count(_CRUSH_TEXT) != 1:
        raise RuntimeError(f"cluttered_table.pddl must contain {_CRUSH_TEXT} exactly once")
    return text.replace(
        _CRUSH_TEXT, f"(probabilistic {probability_text(crush_probability)} (crushed ?c))"
    )


@dataclass(frozen=True)
class Model:
    """The objects of one instance and what they mean.

    ``target``: the can to hold (pick task), ``None`` in the clear task; ``cans``: every can,
    the target first; ``delicate``: the cans a grasp may crush, with ``crush_probability``;
    ``sectors``: ``(trajectory, low, high)`` for each pick trajectory of the target, the range of
    finger-closing headings (degrees, modulo 180) it stands for (none without a target);
    ``clear``: the cans the clear task takes off the table (empty in the pick task).
    """

    target: str | None
    cans: tuple[str, ...]
    delicate: tuple[str, ...]
    crush_probability: float
    sectors: tuple[tuple[str, float, float], ...]
    clear: tuple[str, ...] = ()

    @classmethod
    def make(cls, target: str, cans: Sequence[str], delicate: Sequence[str],
             crush_probability: float) -> Model:
        """The model with the target's three heading sectors (see the module docstring)."""
        sectors = tuple(
            (f"traj_pick_{target}_{lo}", float(lo), float(lo + SECTOR_WIDTH))
            for lo in range(0, 180, SECTOR_WIDTH)
        )
        return cls(target, tuple(cans), tuple(delicate), crush_probability, sectors)

    @classmethod
    def make_clear(cls, clear: Sequence[str], cans: Sequence[str], delicate: Sequence[str],
                   crush_probability: float) -> Model:
        """The clear task's model: no target, every can with one pick trajectory."""
        return cls(None, tuple(cans), tuple(delicate), crush_probability, (), tuple(clear))

    @property
    def bystanders(self) -> tuple[str, ...]:
        """The clear task's other cans: picked only to get them out of a trajectory's way."""
        return tuple(c for c in self.cans if self.clear and c not in self.clear)

    @property
    def goal_atoms(self) -> tuple[str, ...]:
        """The PPDDL goal as a conjunction of positive ground atoms."""
        if self.target is not None:
            return (f"(holding {self.target})",)
        return ("(handempty)",) + tuple(f"(cleared {c})" for c in self.clear)

    @property
    def others(self) -> tuple[str, ...]:
        """The cans other than the target."""
        return tuple(c for c in self.cans if c != self.target)

    def picks(self, can: str) -> tuple[tuple[str, str], ...]:
        """``(grasp, trajectory)`` symbol pairs of the picks of ``can``."""
        if can == self.target:
            return tuple((t.replace("traj_pick_", "grasp_", 1), t) for t, _, _ in self.sectors)
        return ((f"grasp_{can}", f"traj_pick_{can}"),)

    @staticmethod
    def place_traj(can: str, pose: str) -> str:
        """The trajectory symbol of placing ``can`` at ``pose`` (``pose_side`` or ``pose_bin``)."""
        return f"traj_{'bin' if pose == BIN else 'side'}_{can}"

    @property
    def trajectories(self) -> tuple[str, ...]:
        """Every trajectory symbol: picks of every can, then places of the non-target cans."""
        picks = tuple(t for c in self.cans for _, t in self.picks(c))
        places = tuple(self.place_traj(c, p) for c in self.others for p in (SIDE, BIN))
        return picks + places


def problem_pddl(model: Model, name: str) -> str:
    """The PPDDL problem of an instance: every can on the table, the hand empty; the goal
    :attr:`Model.goal_atoms`."""
    grasps = [g for c in model.cans for g, _ in model.picks(c)]
    init = ["(handempty)"]
    init += [f"(ontable {c})" for c in model.cans]
    init += [f"(delicate {c})" for c in model.delicate]
    init += [f"(to-clear {c})" for c in model.clear]
    init += [f"(after {c} {o})" for o, c in zip(model.clear, model.clear[1:])]
    init += [f"(bystander {c})" for c in model.bystanders]
    for c in model.cans:
        for g, t in model.picks(c):
            init += [f"(grasp-of {g} {c})", f"(pick-traj {t} {g})"]
    for c in model.others:
        init += [f"(place-traj {model.place_traj(c, p)} {c} {p})" for p in (SIDE, BIN)]
    init.append("(= (total-cost) 0)")

    def block(words: Sequence[str], per_line: int = 8) -> str:
        lines = [" ".join(words[i:i + per_line]) for i in range(0, len(words), per_line)]
        return "\n            ".join(lines)

    atoms = model.goal_atoms
    goal = atoms[0] if len(atoms) == 1 else f"(and {block(atoms, 4)})"
    return (
        f"(define (problem {name})\n"
        f"  (:domain cluttered-table)\n"
        f"  (:objects {block(model.cans)} - can\n"
        f"            {block(grasps)} - grasp\n"
        f"            {block(model.trajectories)} - traj)\n"
        f"  (:init {block(init, 4)})\n"
        f"  (:goal {goal})\n"
        f"  (:metric minimize (total-cost)))\n"
    )


def outcomes(model: Model, action: ActionRef) -> tuple[GroundOutcome, ...]:
    """The named outcomes of a ground ``pick`` or ``place``, as the refiners name them, with the
    effects of the PPDDL (see ``domains.registry``'s contract).

    - ``pick(c, g, t)``: ``ok`` holds ``c`` (no longer on the table, no longer cleared); a
      delicate ``c`` also has ``crushed`` (probability ``crush_probability``), which adds
      ``(crushed c)``;
    - ``place(c, p, t)``: ``ok`` empties the hand, puts ``c`` on the table (``pose_side``) or in
      the bin (``pose_bin``), deletes every ``(obstructs t' c)`` and, for a can to clear, adds
      ``(cleared c)``.
    """
    if action.schema == "pick":
        can = PICK.bind(action)["can"]
        ok = Effect(add=(f"(holding {can})",),
                    delete=("(handempty)", f"(ontable {can})", f"(cleared {can})"))
        if can not in model.delicate:
            return (GroundOutcome("ok", 1.0, ok),)
        p = model.crush_probability
        crushed = Effect(add=ok.add + (f"(crushed {can})",), delete=ok.delete)
        return (GroundOutcome("ok", 1.0 - p, ok), GroundOutcome("crushed", p, crushed))
    if action.schema == "place":
        role = PLACE.bind(action)
        can = role["can"]
        where = f"(in-bin {can})" if role["pose"] == BIN else f"(ontable {can})"
        freed = tuple(f"(obstructs {t} {can})" for t in model.trajectories)
        done = (f"(cleared {can})",) if can in model.clear else ()
        placed = Effect(add=("(handempty)", where) + done, delete=(f"(holding {can})",) + freed)
        return (GroundOutcome("ok", 1.0, placed),)
    raise ValueError(f"the cluttered-table domain has no action {action.schema!r}")
