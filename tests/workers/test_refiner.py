"""The refiner interface and RTL-path jobs, with injected lambda geometry (no simulator).

The refiners here choose a value per action and encode it in the successor's flags; the "world"
is ``None``. What is tested is the contract around them: every outcome's successor, the search
continuing from the followed outcome, failure depth and facts in the wire result, the checks on
what a refiner yields, the world cache, and the wire form of jobs and results.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

import workers.concretize as concretize_module
import workers.refine_path as refine_path_module
import workers.refiner as refiner_module
from common.concrete_state import ConcreteState, RobotConfig
from common.path_cost import PRODUCT, SUM, path_cost
from common.pick_place import (
    PICK,
    PLACE,
    PickPlaceParams,
    domain_size,
    outcomes,
    pick_place_scene,
)
from common.refinement import (
    PROTOCOL_VERSION,
    ActionConcretization,
    ActionRef,
    Budget,
    Effect,
    GroundOutcome,
    OutcomeState,
    PathStep,
    RefinementJob,
    RefinementResult,
    Segment,
    WireFormatError,
    probabilities_sum_to_one,
)
from common.scene import Scene, panda_robot
from tests.workers.fake_clock import FakeClock
from workers.concretize import Failure
from workers.refine_path import JobError, refine_path
from workers.refiner import ActionRefiner, RefinerContractError, concretization, step_seed
from workers.world_cache import MissingScene, UnknownDomainError, WorldCache, resolve_builtin

SCENE = Scene((), panda_robot())
HOME = panda_robot().home


def _state(**flags) -> ConcreteState:
    return ConcreteState.make(RobotConfig(HOME), flags=flags)


def _outcomes(schema, names=("ok",)):
    """Named outcomes of equal probability, each adding ``(<schema> <name>)``."""
    return tuple(GroundOutcome(name, 1.0 / len(names), Effect((f"({schema} {name})",)))
                 for name in names)


def _refiner(schema, options, feasible=lambda s, v: True, facts=lambda s, v: (), *,
             knows=None, broken=None):
    """A lambda refiner choosing ``options`` in order; successor flag ``schema`` = value, and for
    an outcome other than the first also ``<schema>_<outcome>`` = True. It knows the outcome
    names ``knows`` (default: whatever the step names)."""

    def generate(state, action, expected, ctx):
        for v in options:
            if not feasible(state, v):
                yield Failure(tuple(facts(state, v)), f"{schema}={v} infeasible")
                continue
            flags = dict(state.flags)
            flags[schema] = v
            successors = {}
            for i, o in enumerate(expected):
                if knows is not None and o.name not in knows:
                    continue
                f = dict(flags)
                if i:
                    f[f"{schema}_{o.name}"] = True
                successors[o.name] = _state(**f)
            start = (9.0,) * 7 if broken == "bad-start" else HOME
            segments = (Segment((start, HOME)),)
            if broken == "missing-outcome":
                o = expected[0]
                yield ActionConcretization(action, ((schema, float(v)),), segments, (
                    OutcomeState(o.name, o.probability, o.effect, successors[o.name]),))
                continue
            yield concretization(action, ((schema, float(v)),), segments, successors, expected)

    return ActionRefiner(schema, generate)


def _cache(library):
    return WorldCache(resolve=lambda domain: (lambda world, params: library),
                      build=lambda scene: (None, lambda: None))


def _job(steps, **kw) -> RefinementJob:
    kw.setdefault("budget", Budget(samples_per_action=10, max_time=5.0, motion_time=1.0))
    return RefinementJob("job-1", "problem-1", "lambda", SCENE, _state(), tuple(steps), **kw)


def _step(schema, outcome="ok", names=None):
    """A step of ``schema`` following ``outcome``; its outcomes ``names`` (default ``ok``, and
    ``outcome`` when it is another)."""
    names = names or (("ok",) if outcome == "ok" else ("ok", outcome))
    return PathStep(ActionRef(schema, (f"{schema}_arg",)), outcome, _outcomes(schema, names))


def test_refine_path_finds_the_one_feasible_combination():
    library = {
        "grasp": _refiner("grasp", range(5)),
        "place": _refiner("place", range(5)),
        "move": _refiner("move", [0], feasible=lambda s, v: (s.flag("grasp"), s.flag("place")) == (3, 1),
                         facts=lambda s, v: ["(obstructs t b)"]),
    }
    result = refine_path(_job([_step("grasp"), _step("place"), _step("move")]), _cache(library))
    assert result.refined and result.failure is None
    assert [c.value(c.action.schema) for c in result.concretizations] == [(3.0,), (1.0,), (0.0,)]
    assert result.samples_per_depth == (4, 17, 17)
    assert (result.job_id, result.attempt) == ("job-1", 0)


def test_every_outcome_has_a_successor_and_the_path_follows_the_chosen_one():
    library = {"pick": _refiner("pick", [1]), "place": _refiner("place", [2])}
    job = _job([_step("pick", "crushed"), _step("place")])
    result = refine_path(job, _cache(library))
    pick, place = result.concretizations
    assert [o.name for o in pick.outcomes] == ["ok", "crushed"]
    assert pick.outcome("ok").state.flag("pick_crushed") is None
    assert pick.outcome("crushed").state.flag("pick_crushed") is True
    # The place was refined from the crushed successor.
    assert place.outcome("ok").state.flag("pick_crushed") is True


def test_failure_reports_depth_facts_and_the_prefix():
    library = {
        "pick": _refiner("pick", range(2)),
        "move": _refiner("move", range(3), feasible=lambda s, v: False,
                         facts=lambda s, v: [f"(obstructs traj{v} blue)"]),
        "place": _refiner("place", range(2)),
    }
    job = _job([_step("pick"), _step("move"), _step("place")])
    result = refine_path(job, _cache(library))
    assert result.status == "failed" and not result.refined
    assert result.failure.depth == 1
    assert result.failure.facts == ("(obstructs traj0 blue)", "(obstructs traj1 blue)",
                                    "(obstructs traj2 blue)")
    assert "(move move_arg)" in result.failure.reason and "infeasible" in result.failure.reason
    assert len(result.concretizations) == 1 and result.concretizations[0].action.schema == "pick"
    assert result.samples_per_depth == (2, 6, 0)


def test_time_budget_gives_a_timeout_result_after_the_candidates_it_pays_for(monkeypatch):
    """A refiner that never runs out, each candidate costing 1/16 s: a 1 s job budget draws 16
    candidates (not the 10**9 allowed), and the result says ``timeout`` with a failure."""
    clock = FakeClock()
    for module in (concretize_module, refine_path_module, refiner_module):
        monkeypatch.setattr(module, "time", clock)

    def forever(state, action, outcomes, ctx):
        while True:
            clock.now += 1 / 16
            yield Failure(("(slow)",))

    slow = ActionRefiner("slow", forever)
    job = _job([_step("slow")], budget=Budget(samples_per_action=10**9, max_time=1.0))
    result = refine_path(job, _cache({"slow": slow}))
    assert result.status == "timeout" and result.failure is not None
    assert result.samples_per_depth == (16,)
    assert result.time_s == 1.0


def test_a_concretization_missing_an_outcome_breaks_the_contract():
    library = {"pick": _refiner("pick", [1], broken="missing-outcome")}
    with pytest.raises(RefinerContractError, match="outcomes"):
        refine_path(_job([_step("pick", names=("ok", "crushed"))]), _cache(library))


def test_an_outcome_the_refiner_does_not_know_breaks_the_contract():
    library = {"pick": _refiner("pick", [1], knows=("ok",))}
    with pytest.raises(RefinerContractError, match=r"no concrete successor .*'crushed'"):
        refine_path(_job([_step("pick", "crushed")]), _cache(library))


def test_a_trajectory_must_start_at_the_states_configuration():
    library = {"pick": _refiner("pick", [1], broken="bad-start")}
    with pytest.raises(RefinerContractError, match="start"):
        refine_path(_job([_step("pick")]), _cache(library))


def test_unknown_schema_is_a_job_error():
    library = {"pick": _refiner("pick", [1])}
    with pytest.raises(JobError, match="no refiner"):
        refine_path(_job([_step("fly")]), _cache(library))


def test_a_step_follows_one_of_its_own_outcomes():
    with pytest.raises(ValueError, match="crushed"):
        PathStep(ActionRef("pick", ("a",)), "crushed", _outcomes("pick"))
    with pytest.raises(WireFormatError, match="crushed"):
        data = _job([_step("pick")]).to_plain()
        data["steps"][0]["outcome"] = "crushed"
        RefinementJob.from_plain(data)


def _scene(name):
    return Scene((), panda_robot(), (("name", name),))


def test_world_cache_builds_a_world_once_per_scene_and_refiners_once_per_params():
    built, factories = [], []

    def build(scene):
        built.append(scene)
        return object(), lambda: None

    def resolve(domain):
        def factory(world, params):
            factories.append((domain, params))
            return {"pick": _refiner("pick", [1])}
        return factory

    cache = WorldCache(resolve=resolve, build=build)
    job = _job([_step("pick")])
    for _ in range(3):
        assert refine_path(job, cache).refined
    other_problem = RefinementJob("job-2", "problem-2", "lambda", SCENE, _state(), job.steps,
                                  params={"slots": [1, 2]})
    assert refine_path(other_problem, cache).scenes == (SCENE.digest(),)
    assert cache.builds == 1 and built == [SCENE]
    assert factories == [("lambda", {}), ("lambda", {"slots": [1, 2]})]


def test_world_cache_evicts_the_least_recently_used_scene():
    released = []
    cache = WorldCache(resolve=lambda d: (lambda w, p: {}),
                       build=lambda scene: (object(), lambda: released.append(scene)),
                       capacity=2)
    a, b, c = _scene("a"), _scene("b"), _scene("c")
    for scene in (a, b, a, c):
        cache.get(RefinementJob("j", "p", "lambda", scene, _state(), ()))
    assert released == [b] and cache.digests() == (a.digest(), c.digest())
    cache.close()
    assert released == [b, a, c] and len(cache) == 0


def test_a_job_naming_a_scene_the_cache_lacks_must_carry_it():
    cache = _cache({"pick": _refiner("pick", [1])})
    job = _job([_step("pick")])
    with pytest.raises(MissingScene) as caught:
        refine_path(job.without_scene(), cache)
    assert caught.value.digest == SCENE.digest()
    assert refine_path(job, cache).refined
    assert refine_path(job.without_scene(), cache).refined  # now it is loaded
    data = job.to_plain()
    data["scene_digest"] = "0" * 24
    with pytest.raises(WireFormatError, match="digest"):
        RefinementJob.from_plain(data)


def test_builtin_resolver_knows_pick_place_only():
    assert callable(resolve_builtin("pick_place"))
    with pytest.raises(UnknownDomainError):
        resolve_builtin("no_such_domain")


def test_step_seeds_are_reproducible_and_distinct():
    assert step_seed(7, 2, 0) == step_seed(7, 2, 0)
    seeds = {step_seed(7, d, c) for d in range(5) for c in range(5)}
    assert len(seeds) == 25


# -- wire types ------------------------------------------------------------------------------------


def test_job_round_trips_through_msgpack():
    problem = pick_place_scene(delicate=("can1",))
    job = RefinementJob(
        "j", "k", "pick_place", problem.scene, _state(crushed=False),
        (_step("pick", "crushed"), _step("place")), seed=3,
        budget=Budget(4, 12.5, 0.5), params=problem.params.to_plain(), attempt=2,
    )
    back = RefinementJob.from_msgpack(job.to_msgpack())
    assert back == job and back.version == PROTOCOL_VERSION
    assert PickPlaceParams.from_plain(back.params_dict) == problem.params
    named = RefinementJob.from_msgpack(job.without_scene().to_msgpack())
    assert named.scene is None and named.scene_digest == problem.scene.digest()
    assert len(job.without_scene().to_msgpack()) < len(job.to_msgpack()) / 2


def test_result_round_trips_through_msgpack():
    library = {"pick": _refiner("pick", [1]),
               "move": _refiner("move", [0], feasible=lambda s, v: False,
                                facts=lambda s, v: ["(blocked)"])}
    pick = _step("pick", names=("ok", "crushed"))
    for steps in ([pick], [pick, _step("move")]):
        result = refine_path(_job(steps), _cache(library))
        assert RefinementResult.from_msgpack(result.to_msgpack()) == result


def test_other_protocol_versions_are_refused():
    data = _job([_step("pick")]).to_plain()
    data["v"] = PROTOCOL_VERSION + 1
    with pytest.raises(WireFormatError, match="version"):
        RefinementJob.from_plain(data)
    with pytest.raises(WireFormatError):
        RefinementResult.from_msgpack(b"\xc1not msgpack")


# -- the abstract side of pick and place ----------------------------------------------------------


def test_pick_of_a_delicate_can_has_two_outcomes_summing_to_one():
    params = pick_place_scene(delicate=("can1",), crush_probability=0.3).params
    ok, crushed = outcomes(ActionRef("pick", ("can1", "g", "t")), params)
    assert (ok.name, crushed.name) == ("ok", "crushed")
    assert probabilities_sum_to_one([ok.probability, crushed.probability])
    assert "(crushed can1)" in crushed.effect.add
    (only,) = outcomes(ActionRef("pick", ("can2", "g", "t")), params)
    assert only.probability == 1.0
    (placed,) = outcomes(ActionRef("place", ("can2", "pose_bin", "t")), params)
    assert "(at can2 pose_bin)" in placed.effect.add


def test_domain_sizes_give_the_path_cost_estimate():
    pick, place = ActionRef("pick", ("c", "g", "t")), ActionRef("place", ("c", "p", "t"))
    assert domain_size(pick) == PICK.domain_size == 12
    sizes = {"pick": domain_size(pick), "place": domain_size(place)}
    assert path_cost([pick, place], sizes, PRODUCT) == PICK.domain_size * PLACE.domain_size
    assert path_cost([pick, place], sizes, SUM) == PICK.domain_size + PLACE.domain_size
    assert path_cost([pick, place], sizes) == path_cost([pick, place], sizes, SUM)
    with pytest.raises(ValueError):
        PICK.bind(ActionRef("pick", ("c",)))


def test_pose_symbols_map_to_regions():
    params = pick_place_scene().params
    assert params.region_for_pose("pose_bin").name == "bin"
    assert params.region_for_pose("pose_anything").name == "table"
    assert PickPlaceParams.from_plain(params.to_plain()) == params


@pytest.mark.parametrize("module", [
    "common.refinement", "common.pick_place", "common.policy_file",
    "cli.policy_commands", "cli.main",
])
def test_shared_and_coordinator_modules_never_import_pybullet(module):
    code = f"import sys, {module}; print('\\n'.join(sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = {m.split(".")[0] for m in out.stdout.split()}
    assert not loaded & {"pybullet", "ompl", "workers"}, module


def test_workers_modules_never_import_the_web_stack():
    for module in ("workers.refiner", "workers.refine_path", "workers.world_cache",
                   "workers.manip.pick_place", "workers.validate", "workers.render"):
        code = f"import sys, {module}; print('\\n'.join(sys.modules))"
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             check=True)
        assert not {m.split(".")[0] for m in out.stdout.split()} & {"fastapi", "uvicorn"}, module
