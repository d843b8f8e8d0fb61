"""``stamp execute --simulate`` (``cli/execute_command.py``) and its simulation
(``workers/simulate.py``): trajectory durations derived by hand from the velocity limits,
outcomes drawn with their probabilities, steps played in real time with the held object
carried, the execution loop against a scripted server, argument errors, and one execution end
to end against a real ``stamp serve`` while it refines."""

from __future__ import annotations

import json
import math
import random
import subprocess
import sys
import time

import pytest

from cli.execute_command import ExecutionStopped, run_execution
from common.concrete_state import ConcreteState, HeldObject, Pose, RobotConfig
from common.refinement import ActionRef, Segment
from common.scene import PANDA_HOME, Body, Cylinder, Scene, panda_robot, uav_robot
from tests.service.server import ROOT, Server
from workers.replay import load_replay_world
from workers.simulate import (
    FLYING_BASE_SPEED_M_S,
    MOBILE_BASE_SPEED_M_S,
    ExecutedStep,
    base_velocity_limits,
    check_speed,
    executed_policy,
    motion_duration,
    play_step,
    sample_outcome,
    trajectory_duration,
    velocity_limits,
)

PANDA_LIMITS = (2.175,) * 4 + (2.61,) * 3
"""The velocity limits of pybullet_data's Panda URDF, joints 1 to 7 (rad/s)."""


def _moved(q, joint, by):
    q = list(q)
    q[joint] += by
    return tuple(q)


@pytest.fixture(scope="module")
def panda_world():
    world = load_replay_world(Scene(
        (Body("can", Cylinder(0.03, 0.12), Pose((0.5, 0.0, 0.06)), movable=True),),
        panda_robot()))
    yield world
    world.close()


# -- durations ------------------------------------------------------------------------------------


def test_moving_panda_joint_1_by_its_velocity_limit_takes_one_second():
    path = (PANDA_HOME, _moved(PANDA_HOME, 0, 2.175))
    assert trajectory_duration([Segment(path)], PANDA_LIMITS) == pytest.approx(1.0)
    assert trajectory_duration([Segment(path)], PANDA_LIMITS, speed=2.0) == pytest.approx(0.5)
    assert trajectory_duration([Segment(path)], PANDA_LIMITS, speed=1000.0) == pytest.approx(1e-3)


def test_the_slowest_coordinate_sets_the_pace_of_a_straight_motion():
    # joint 1 by 1.0875 rad (0.5 s at 2.175 rad/s) and joint 5 by 5.22 rad (2 s at 2.61 rad/s)
    b = _moved(_moved(PANDA_HOME, 0, 1.0875), 4, -5.22)
    assert motion_duration(PANDA_HOME, b, PANDA_LIMITS) == pytest.approx(2.0)


def test_waypoints_add_up_and_segments_meeting_at_a_waypoint_add_nothing():
    a, b = PANDA_HOME, _moved(PANDA_HOME, 0, 2.175)
    c = _moved(b, 6, 1.305)  # joint 7 by half its 2.61 rad/s: 0.5 s
    held = HeldObject("can", Pose())
    segments = [Segment((a, b)), Segment((b, c, b), held)]
    assert trajectory_duration(segments, PANDA_LIMITS) == pytest.approx(1.0 + 0.5 + 0.5)
    assert trajectory_duration([Segment((a,))], PANDA_LIMITS) == 0.0


def test_a_mobile_base_drives_1_m_in_2_s_and_turns_the_shorter_way():
    limits = base_velocity_limits("mobile")
    assert limits == (0.5, 0.5, 1.0) and MOBILE_BASE_SPEED_M_S == 0.5
    assert motion_duration((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), limits) == pytest.approx(2.0)
    # diagonal: each of x and y moves 1 m at 0.5 m/s, at once
    assert motion_duration((0.0, 0.0, 0.0), (1.0, 1.0, 0.0), limits) == pytest.approx(2.0)
    # 3.0 -> -3.0 rad wraps through pi: a turn of 2 pi - 6 = 0.2832 rad at 1 rad/s
    assert motion_duration((0.0, 0.0, 3.0), (0.0, 0.0, -3.0), limits, wrapped=(2,)) \
        == pytest.approx(2 * math.pi - 6.0)


def test_a_flying_base_flies_1_m_per_second_and_turns_1_rad_per_second():
    limits = base_velocity_limits("flying")
    assert limits == (1.0, 1.0, 1.0, 1.0) and FLYING_BASE_SPEED_M_S == 1.0
    assert motion_duration((0, 0, 1.0, 0), (0, 0, 2.5, 0), limits) == pytest.approx(1.5)
    assert motion_duration((0, 0, 1.0, 0), (0, 0, 1.0, -0.25), limits) == pytest.approx(0.25)
    assert base_velocity_limits("fixed") == ()


def test_velocity_limits_come_from_the_urdf_after_the_base(panda_world):
    assert velocity_limits(panda_world) == pytest.approx(PANDA_LIMITS)
    mobile = load_replay_world(Scene((), panda_robot(Pose((0.0, 0.0, 0.3)), mobile=True)))
    uav = load_replay_world(Scene((), uav_robot()))
    try:
        assert velocity_limits(mobile) == pytest.approx((0.5, 0.5, 1.0) + PANDA_LIMITS)
        assert velocity_limits(uav) == (1.0, 1.0, 1.0, 1.0)
    finally:
        mobile.close()
        uav.close()


@pytest.mark.parametrize("speed", [0.0, -1.0, math.inf, math.nan])
def test_a_speed_that_is_not_finite_and_positive_is_refused(speed):
    with pytest.raises(ValueError, match="speed must be a finite number above 0"):
        check_speed(speed)


def test_a_configuration_of_the_wrong_length_is_refused():
    with pytest.raises(ValueError, match="7 velocity limits"):
        motion_duration((0.0, 0.0), (1.0, 1.0), PANDA_LIMITS)


# -- outcomes -------------------------------------------------------------------------------------


def test_the_first_draw_of_seed_1_picks_the_outcome_whose_interval_holds_0_134():
    # random.Random(1).random() == 0.13436424411240122
    ok_crushed = [{"name": "ok", "probability": 0.8}, {"name": "crushed", "probability": 0.2}]
    assert sample_outcome(ok_crushed, random.Random(1)) == "ok"  # [0, 0.8)
    assert sample_outcome([{"name": "crushed", "probability": 0.1},
                           {"name": "ok", "probability": 0.9}], random.Random(1)) == "ok"
    assert sample_outcome([{"name": "a", "probability": 0.2},
                           {"name": "b", "probability": 0.8}], random.Random(1)) == "a"
    # random.Random(2).random() == 0.956...: the last interval [0.8, 1)
    assert sample_outcome(ok_crushed, random.Random(2)) == "crushed"


def test_outcomes_are_drawn_with_their_probabilities_over_many_draws():
    rng = random.Random(7)
    outcomes = [{"name": "ok", "probability": 0.8}, {"name": "crushed", "probability": 0.2},
                {"name": "never", "probability": 0.0}]
    draws = [sample_outcome(outcomes, rng) for _ in range(10_000)]
    # binomial standard deviation sqrt(0.8 * 0.2 / 10000) = 0.004: 0.02 is five of them
    assert draws.count("ok") / len(draws) == pytest.approx(0.8, abs=0.02)
    assert "never" not in draws


def test_probabilities_that_do_not_quite_sum_to_one_never_fall_through():
    class Top(random.Random):
        def random(self):
            return 1.0 - 1e-16

    assert sample_outcome([{"name": "a", "probability": 0.3},
                           {"name": "b", "probability": 0.6999999}], Top()) == "b"


@pytest.mark.parametrize("outcomes", [[], [{"name": "a", "probability": 0.0}],
                                      [{"name": "a", "probability": -0.1}]])
def test_outcomes_without_positive_probability_are_refused(outcomes):
    with pytest.raises(ValueError, match="cannot draw"):
        sample_outcome(outcomes, random.Random(0))


# -- playing a step -------------------------------------------------------------------------------


class FakeTime:
    """A clock that moves only by ``sleep`` (and by ``cost`` per reading, when set)."""

    def __init__(self, cost: float = 0.0) -> None:
        self.now = 0.0
        self.cost = cost
        self.slept: list[float] = []

    def clock(self) -> float:
        self.now += self.cost
        return self.now

    def sleep(self, seconds: float) -> None:
        self.slept.append(seconds)
        self.now += seconds


def test_a_step_sleeps_its_duration_at_the_speed_and_ends_at_its_last_waypoint(panda_world):
    end = _moved(_moved(PANDA_HOME, 0, 0.435), 1, 0.2)  # joint 1: 0.2 s at 2.175 rad/s
    fake = FakeTime()
    state = ConcreteState(RobotConfig(PANDA_HOME))
    took = play_step(panda_world, state, [Segment((PANDA_HOME, end))], PANDA_LIMITS, speed=2.0,
                     clock=fake.clock, sleep=fake.sleep)
    assert took == pytest.approx(0.1) and sum(fake.slept) == pytest.approx(0.1)
    assert len(fake.slept) > 10  # paced along the motion, not one sleep at the end
    import pybullet as p

    joints = [s[0] for s in p.getJointStates(panda_world.robot, panda_world.joints,
                                             physicsClientId=panda_world.client)]
    assert joints == pytest.approx(end, abs=1e-9)


def test_a_step_really_takes_its_duration_at_speed_1(panda_world):
    end = _moved(PANDA_HOME, 0, 0.435)  # 0.2 s
    state = ConcreteState(RobotConfig(PANDA_HOME))
    started = time.monotonic()
    took = play_step(panda_world, state, [Segment((PANDA_HOME, end))], PANDA_LIMITS)
    assert 0.2 <= took <= time.monotonic() - started < 0.5


def test_a_held_object_moves_with_the_gripper_and_stays_where_it_is_released(panda_world):
    grasp = Pose((0.0, 0.0, 0.0))
    state = ConcreteState(RobotConfig(PANDA_HOME), held=HeldObject("can", grasp))
    turned = _moved(PANDA_HOME, 0, 1.0)
    back = PANDA_HOME
    segments = [Segment((PANDA_HOME, turned), HeldObject("can", grasp)), Segment((turned, back))]
    play_step(panda_world, state, segments, PANDA_LIMITS, speed=1000.0)
    panda_world.set_config(turned)
    gripper_there = panda_world.ee_pose().position
    import pybullet as p

    can = p.getBasePositionAndOrientation(panda_world.bodies["can"],
                                          physicsClientId=panda_world.client)[0]
    assert can == pytest.approx(gripper_there, abs=1e-6)  # released at ``turned``


def test_when_setting_poses_is_slower_than_the_motion_the_step_takes_longer(panda_world):
    fake = FakeTime(cost=0.01)  # every clock reading costs 10 ms
    state = ConcreteState(RobotConfig(PANDA_HOME))
    took = play_step(panda_world, state, [Segment((PANDA_HOME, _moved(PANDA_HOME, 0, 0.2)))],
                     PANDA_LIMITS, speed=1000.0, clock=fake.clock, sleep=fake.sleep)
    assert took > trajectory_duration([Segment((PANDA_HOME, _moved(PANDA_HOME, 0, 0.2)))],
                                      PANDA_LIMITS, speed=1000.0)


def test_an_executed_run_renders_as_branch_0(panda_world, tmp_path):
    from workers.render import render_branch

    start = ConcreteState(RobotConfig(PANDA_HOME), (("can", Pose((0.5, 0.0, 0.06))),))
    end = _moved(PANDA_HOME, 0, 0.5)
    step = ExecutedStep(0, start, ActionRef("turn"), (Segment((PANDA_HOME, end)),), "ok", 1.0)
    policy = executed_policy(panda_world.scene, [step],
                             ConcreteState(RobotConfig(end), start.objects), "goal")
    result = render_branch(policy, tmp_path / "run.png", max_frames=3)
    assert result.frames == 3 and len(result.files) == 3
    assert result.path == "n0 -ok-> n1"


# -- the execution loop against a scripted server -------------------------------------------------


def _act(node, outcomes=(("ok", 0.8), ("crushed", 0.2))):
    return {"status": "act", "execution": "e1", "node": node,
            "action": {"name": f"(a{node})", "schema": f"a{node}", "args": []},
            "segments": [], "outcomes": [{"name": n, "probability": q, "segments": []}
                                          for n, q in outcomes], "state": None, "waited_s": 0.0}


def _waiting(node, kind="refinement"):
    return {"status": "waiting", "execution": "e1", "node": node, "for": kind,
            "reason": f"node n{node} is not refined yet"}


def test_the_loop_repolls_while_waiting_and_asks_next_after_an_observation_that_waits():
    script_next = [_waiting(0, "coverage"), _waiting(0, "coverage"), _act(0), _act(1)]
    script_observe = {"ok": [_waiting(1)], "crushed": []}
    calls: list[str] = []

    def next_step(wait):
        calls.append(f"next {wait:g}")
        return script_next.pop(0)

    def observe(name):
        calls.append(f"observe {name}")
        if name == "ok" and script_observe["ok"]:
            return script_observe["ok"].pop(0)
        return {"status": "done", "execution": "e1", "node": 7, "leaf": "goal", "state": None}

    fake = FakeTime()
    run = run_execution(next_step, observe, lambda step, outcome: 2.0,
                        lambda outcomes: outcomes[0]["name"], clock=fake.clock,
                        sleep=fake.sleep)
    # The first request of a step answers at once, the next ones wait on the server.
    assert calls == ["next 0", "next 30", "next 30", "observe ok", "next 30", "observe ok"]
    assert [(s["node"], s["outcome"], s["polls"]) for s in run.steps] == [(0, "ok", 2),
                                                                         (1, "ok", 1)]
    assert run.done["leaf"] == "goal" and run.executing_s == 4.0
    # A long poll that came back at once is followed by a pause of 0.1 s; no other time passed.
    assert run.waited_s == pytest.approx(0.1)


def test_a_hopeless_wait_stops_the_loop_with_the_callers_code():
    def hopeless(answer):
        raise ExecutionStopped(4, "problem p1 has ended")

    with pytest.raises(ExecutionStopped, match="has ended") as stopped:
        run_execution(lambda wait: _waiting(0, "coverage"), lambda name: {}, lambda s, o: 0.0,
                      lambda o: "ok", on_waiting=hopeless, sleep=lambda s: None)
    assert stopped.value.code == 4


def test_the_time_limit_stops_a_loop_that_waits_forever_and_caps_each_wait():
    fake = FakeTime()
    waits: list[float] = []

    def next_step(wait):
        waits.append(wait)
        fake.now += wait  # the server waits as long as it is asked to
        return _waiting(0)

    with pytest.raises(ExecutionStopped, match="--time-limit 45 s") as stopped:
        run_execution(next_step, lambda name: {}, lambda s, o: 0.0, lambda o: "ok",
                      max_time=45.0, clock=fake.clock, sleep=fake.sleep)
    assert stopped.value.code == 3
    assert waits == [0.0, 30.0, 15.0] and fake.now == pytest.approx(45.0)


# -- the command line -----------------------------------------------------------------------------


def _stamp(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cli", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


@pytest.mark.parametrize("args, words", [
    (("p1",), "needs --simulate"),
    (("p1", "--simulate", "--speed", "0"), "must be positive"),
    (("p1", "--simulate", "--speed", "inf"), "must be finite"),
    (("p1", "--simulate", "--start-at", "0"), "must be above 0"),
    (("p1", "--simulate", "--start-at", "1.5"), "must be in [0, 1]"),
    (("p1", "--simulate", "--out", "/no/such/dir/run.gif"), "there is no directory"),
])
def test_bad_arguments_are_one_line_errors_with_exit_code_2(args, words):
    done = _stamp("execute", *args)
    assert done.returncode == 2, done.stderr
    assert words in done.stderr and "Traceback" not in done.stderr


def test_a_server_that_cannot_be_reached_is_one_line_naming_it_with_exit_code_5():
    """Exit 5 (unavailable), as ``stamp watch`` and ``stamp fetch`` give."""
    done = _stamp("execute", "p1", "--simulate", "--server", "http://127.0.0.1:9")
    assert done.returncode == 5
    assert done.stderr.strip().count("\n") == 0 and "Traceback" not in done.stderr
    assert "cannot reach http://127.0.0.1:9" in done.stderr


# -- end to end -----------------------------------------------------------------------------------


@pytest.mark.slow
def test_an_execution_starting_at_coverage_0_3_reaches_the_goal_while_the_policy_is_refined(
        tmp_path):
    with Server(tmp_path / "stamp.db", workers=2) as server:
        unknown = _stamp("execute", "nope", "--simulate", "--server", server.url)
        assert unknown.returncode == 2 and "Traceback" not in unknown.stderr
        assert "nope not found" in unknown.stderr and unknown.stderr.count("\n") == 1
        problem = server.submit(domain="cluttered_table", problem="clear-delicate-6", seed=1,
                                time_limit=45)
        done = _stamp("execute", problem, "--simulate", "--start-at", "0.3", "--seed", "1",
                      "--speed", "1000", "--json", "--time-limit", "45", "--server",
                      server.url, timeout=55)
        assert done.returncode == 0, done.stderr
        report = json.loads(done.stdout.strip().splitlines()[-1])
        assert report["reached_goal"] is True and report["leaf"] == "goal"
        assert 0.3 <= report["coverage_at_start"] < 1.0
        assert report["steps"] == len(report["outcomes"]) == len(report["nodes"]) - 1 > 0
        assert report["total_s"] >= report["waited_s"] + report["executing_s"] - 1e-6
        history = server.get(f"/v1/executions/{report['execution']}").json()
        assert history["status"] == "done" and history["reached_goal"] is True
        assert history["coverage_at_start"] == report["coverage_at_start"]
        assert [h["node"] for h in history["history"]] == report["nodes"][:-1]
        assert [h["child"] for h in history["history"]] == report["nodes"][1:]
        assert [h["outcome"] for h in history["history"]] == report["outcomes"]
        assert [h["action"] for h in history["history"]] == report["actions"]
        # A problem that ended below --start-at: the execution cannot go on (exit 4), at once.
        partial = server.submit(domain="find_the_can", seed=1, time_limit=30,
                                target_coverage=0.5)
        assert server.wait_ended(partial, timeout=30)["status"] == "partial"
        stuck = _stamp("execute", partial, "--simulate", "--start-at", "0.9", "--server",
                       server.url, timeout=25)
        assert stuck.returncode == 4 and "Traceback" not in stuck.stderr
        assert "has ended (partial" in stuck.stderr and "below start_at 0.9" in stuck.stderr
        # Leaving early closes the execution on the server (its focus no longer holds the
        # refinement back): the one that could not go on is this service's second, e2.
        assert report["execution"] == "e1"
        assert server.get("/v1/executions/e2").json()["leaf"] == "closed"
