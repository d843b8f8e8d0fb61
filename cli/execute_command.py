"""``stamp execute``: a robot executing a problem's policy while ``stamp serve`` refines it.

``stamp execute ID --simulate`` opens an execution of problem ``ID`` (``POST
/v1/problems/{id}/executions`` with ``start_at``), then loops: it asks for the next step
(``GET /v1/executions/{eid}/next``, asked again while the answer is 202 ``waiting``: for the
coverage to reach ``--start-at``, or for the robot's node to be refined), plays the step's
trajectory in a PyBullet simulation of the problem's scene in real time scaled by ``--speed``
(:mod:`workers.simulate`), draws the outcome with the step's probabilities from
``random.Random(--seed)``, plays that outcome's own motion, reports it (``POST .../observe``)
and goes on until the step is ``done`` (a goal, dead-end or cut-off leaf).

It prints the time waited for planning (from asking for a step to getting one, summed), the
time executing (playing trajectories), the total, the number of steps, whether it reached the
goal and the leaf kind; with ``--json`` one JSON object with the nodes, outcomes and waits too.
``--out run.gif`` draws the executed run as ``stamp render`` draws a branch.

``--server`` and ``--token`` are the other client commands' (:mod:`cli.client_commands`).
Exit codes: 0 the execution ended (at any leaf: ``reached_goal`` says which), 2 bad input (an
unknown problem, a scene that does not load, an unwritable ``--out``), 3 ``--time-limit``
reached, 4 the execution cannot go on (the problem ended with its coverage below
``--start-at``, or without refining the robot's node), 5 the server cannot be reached or failed
(or answered a step that cannot be played).

An execution the command leaves early (``--time-limit``, Ctrl-C, an error) is closed on the
server (``DELETE /v1/executions/{eid}``), so that its problem refines the whole policy again.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import random
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from cli.arguments import fraction, non_negative_int, positive_float
from cli.client_commands import DEFAULT_SERVER, Client, ClientError
from cli.exit_codes import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, EXIT_TIMEOUT, EXIT_UNAVAILABLE

STEP_WAIT_S = 30.0
"""How long one step request waits on the server while the step is ``waiting``."""
HTTP_MARGIN_S = 30.0
"""How much longer than :data:`STEP_WAIT_S` the client waits for an answer."""
REPOLL_PAUSE_S = 0.1
"""The pause before asking again after a ``waiting`` answer that came back at once."""
ENDED = ("solved", "partial", "infeasible", "timeout", "failed", "cancelled")
"""Problem statuses after which nothing more is refined."""
GIF_MAX_FRAMES = 150
"""At most this many frames in ``--out``."""
TEXT_KEYS = ("waited_s", "executing_s", "total_s", "steps", "reached_goal", "leaf")
"""What the text output prints, one per line."""


class ExecutionStopped(Exception):
    """The execution cannot go on: the exit code and the message to print."""

    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code = code


@dataclass
class ExecutionRun:
    """What :func:`run_execution` did: each step played (node, action, outcome, times), the
    final ``done`` answer, and the times (s): waiting for steps, playing them, in all."""

    steps: list[dict[str, Any]] = field(default_factory=list)
    done: dict[str, Any] | None = None
    waited_s: float = 0.0
    executing_s: float = 0.0
    total_s: float = 0.0


def run_execution(next_step: Callable[[float], dict], observe: Callable[[str], dict],
                  play: Callable[[dict, dict], float], choose: Callable[[list[dict]], str], *,
                  on_waiting: Callable[[dict], None] = lambda answer: None,
                  wait: float = STEP_WAIT_S, max_time: float = math.inf,
                  clock: Callable[[], float] = time.monotonic,
                  sleep: Callable[[float], None] = time.sleep) -> ExecutionRun:
    """Run one execution to its end: get the step (``next_step(0)``, then ``next_step(s)``
    waiting up to ``s`` seconds on the server, ``wait`` or what is left of ``max_time``, while
    it answers ``waiting``; ``on_waiting(answer)`` may raise :class:`ExecutionStopped` when the
    wait is hopeless), ``play(step, outcome)`` its trajectory and the outcome
    ``choose(outcomes)`` drew (seconds it took), ``observe(name)`` (which answers the next step
    at once, ``waiting`` or not), until ``done``.

    Every step's first request answers at once, so a hopeless wait is found without waiting
    ``wait`` seconds first. ``max_time``: seconds in all, after which it stops with
    :data:`EXIT_TIMEOUT`."""
    run = ExecutionRun()
    started = clock()

    def settle(ask: Callable[[], dict]) -> tuple[dict, float, int]:
        """The first answer that is not ``waiting``, the seconds until it came, the 202s."""
        asked, polls = clock(), 0
        while True:
            sent = clock()
            answer = ask()
            if answer.get("status") != "waiting":
                return answer, clock() - asked, polls
            polls += 1
            on_waiting(answer)
            left = max_time - (clock() - started)
            if left <= 0.0:
                raise ExecutionStopped(EXIT_TIMEOUT, f"--time-limit {max_time:g} s reached "
                                                     f"while waiting: {answer.get('reason')}")
            if clock() - sent < REPOLL_PAUSE_S and polls > 1:
                sleep(REPOLL_PAUSE_S)
            # An observation is taken once; after it, only ask again.
            ask = functools.partial(next_step, min(wait, left))

    answer, waited, polls = settle(lambda: next_step(0.0))
    while True:
        run.waited_s += waited
        if answer.get("status") == "done":
            run.done = answer
            break
        if answer.get("status") != "act":
            raise ExecutionStopped(EXIT_FAILED, f"the server answered a step of status "
                                                f"{answer.get('status')!r}")
        name = choose(answer["outcomes"])
        outcome = next(o for o in answer["outcomes"] if o["name"] == name)
        seconds = play(answer, outcome)
        run.executing_s += seconds
        run.steps.append({"node": answer["node"], "action": answer["action"]["name"],
                          "outcome": name, "probability": outcome["probability"],
                          "waited_s": waited, "polls": polls,
                          "server_waited_s": answer.get("waited_s", 0.0),
                          "executed_s": seconds})
        if clock() - started > max_time:
            raise ExecutionStopped(EXIT_TIMEOUT, f"--time-limit {max_time:g} s reached after "
                                                 f"{len(run.steps)} steps")
        answer, waited, polls = settle(lambda: observe(name))
    run.total_s = clock() - started
    return run


# -- the command ----------------------------------------------------------------------------------


def _speed(text: str) -> float:
    value = positive_float(text)
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {value}")
    return value


def _start_at(text: str) -> float:
    value = fraction(text)
    if value <= 0.0:
        raise argparse.ArgumentTypeError(f"must be above 0, got {value}")
    return value


def _hopeless(client: Client, problem_id: str) -> Callable[[dict], None]:
    """An ``on_waiting`` that stops the execution when its problem has ended: what it waits
    for (coverage, or its node's refinement) will then never come."""

    def check(answer: dict) -> None:
        view = client.json("GET", f"/v1/problems/{problem_id}")
        if view.get("status") not in ENDED:
            return
        retry = client.json("GET", f"/v1/executions/{answer['execution']}/next?wait=0")
        if retry.get("status") != "waiting":  # it moved on just as the problem ended
            return
        raise ExecutionStopped(EXIT_FAILED, f"problem {problem_id} has ended "
                                            f"({view['status']}, coverage "
                                            f"{view.get('coverage')}) and the execution "
                                            f"cannot go on: {answer.get('reason')}")

    return check


def execute(client: Client, problem_id: str, *, start_at: float, whole_policy: bool,
            seed: int, speed: float, out: str | None = None, max_time: float = math.inf
            ) -> dict[str, Any]:
    """Execute problem ``problem_id``'s policy in a simulation of its scene (the module
    docstring); the report ``stamp execute`` prints. Raises :class:`ClientError` or
    :class:`ExecutionStopped` (a step the server answered that cannot be played is one, with
    :data:`EXIT_UNAVAILABLE`)."""
    from workers.quiet_import import import_pybullet

    import_pybullet()
    from common.concrete_state import ConcreteState
    from common.refinement import ActionRef, Segment
    from common.scene import Scene
    from workers.replay import SceneLoadError, load_replay_world
    from workers.simulate import (
        ExecutedStep,
        check_speed,
        executed_policy,
        play_step,
        sample_outcome,
        velocity_limits,
    )

    check_speed(speed)
    client.json("GET", f"/v1/problems/{problem_id}")  # 404 for an unknown problem
    try:
        scene = Scene.from_plain(client.json("GET", f"/v1/problems/{problem_id}/scene"))
        world = load_replay_world(scene)
    except (SceneLoadError, ValueError, KeyError, TypeError) as exc:
        raise ExecutionStopped(EXIT_BAD_INPUT, f"the scene of {problem_id} does not load "
                                               f"here: {exc}") from None
    rng = random.Random(seed)
    executed: list[ExecutedStep] = []
    try:
        limits = velocity_limits(world)
        opened = client.json("POST", f"/v1/problems/{problem_id}/executions",
                             {"start_at": start_at, "whole_policy": whole_policy})
        eid = opened["id"]

        def play(step: dict, outcome: dict) -> float:
            state = ConcreteState.from_plain(step["state"])
            segments = tuple(Segment.from_plain(s) for s in step["segments"])
            drift = tuple(Segment.from_plain(s) for s in outcome.get("segments") or ())
            executed.append(ExecutedStep(
                step["node"], state, ActionRef.from_plain(step["action"]), segments,
                outcome["name"], float(outcome["probability"]), drift))
            return play_step(world, state, segments + drift, limits, speed=speed)

        finished = False
        try:
            run = run_execution(
                lambda wait: client.json("GET", f"/v1/executions/{eid}/next?wait={wait:.3f}"),
                lambda name: client.json("POST", f"/v1/executions/{eid}/observe",
                                         {"outcome": name, "wait": 0}),
                play, lambda outcomes: sample_outcome(outcomes, rng),
                on_waiting=_hopeless(client, problem_id), max_time=max_time)
            finished = True
        except (KeyError, TypeError, ValueError) as exc:  # what the server answered
            raise ExecutionStopped(EXIT_UNAVAILABLE, f"execution {eid}: a step the server "
                                                     f"answered cannot be played: "
                                                     f"{type(exc).__name__}: {exc}") from None
        finally:
            if not finished:  # leaving early: the robot stops, the problem refines it all
                try:
                    client.json("DELETE", f"/v1/executions/{eid}")
                except ClientError:
                    pass
        history = client.json("GET", f"/v1/executions/{eid}")
    finally:
        world.close()
    done = run.done or {}
    report: dict[str, Any] = {
        "problem": problem_id, "execution": eid, "start_at": start_at, "seed": seed,
        "speed": speed,
        "waited_s": round(run.waited_s, 6), "executing_s": round(run.executing_s, 6),
        "total_s": round(run.total_s, 6), "steps": len(run.steps),
        "reached_goal": done.get("leaf") == "goal", "leaf": done.get("leaf"),
        "coverage_at_start": history.get("coverage_at_start"),
        "nodes": [s["node"] for s in run.steps] + [done.get("node")],
        "outcomes": [s["outcome"] for s in run.steps],
        "actions": [s["action"] for s in run.steps],
        "step_waits": [{"node": s["node"], "waited_s": round(s["waited_s"], 6),
                        "polls": s["polls"], "server_waited_s": s["server_waited_s"]}
                       for s in run.steps],
        "waits": history.get("waits", []),
    }
    if out is not None:
        from workers.render import render_branch
        from workers.render_frames import RenderError

        final = None if done.get("state") is None else ConcreteState.from_plain(done["state"])
        try:
            drawn = render_branch(executed_policy(scene, executed, final, done.get("leaf")),
                                  out, max_frames=GIF_MAX_FRAMES)
        except (RenderError, SceneLoadError) as exc:
            raise ExecutionStopped(EXIT_BAD_INPUT, f"--out {out}: {exc}") from None
        report["out"] = list(drawn.files)
    return report


def _cmd_execute(args: argparse.Namespace) -> int:
    if not args.simulate:
        print("error: stamp execute needs --simulate (the only robot it drives so far is a "
              "PyBullet simulation)", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.out is not None:
        from common.files import output_problem

        if problem := output_problem(args.out):
            print(f"error: --out {args.out}: {problem}", file=sys.stderr)
            return EXIT_BAD_INPUT
    server = args.server or os.environ.get("STAMP_SERVER") or DEFAULT_SERVER
    client = Client(server, args.token or os.environ.get("STAMP_TOKEN") or None,
                    timeout=STEP_WAIT_S + HTTP_MARGIN_S)
    try:
        report = execute(client, args.id, start_at=args.start_at,
                         whole_policy=args.whole_policy, seed=args.seed, speed=args.speed,
                         out=args.out, max_time=args.time_limit)
    except ClientError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.code
    except ExecutionStopped as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.code
    except ImportError as exc:
        print(f"error: stamp execute --simulate needs the worker extra (PyBullet): pip install "
              f"'stamp[worker]' ({exc})", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.json:
        print(json.dumps(report))
    else:
        for key in TEXT_KEYS:
            print(f"{key:<13} {report[key]}")
        if "out" in report:
            print(f"{'out':<13} {report['out'][0] if len(report['out']) == 1 else args.out}")
    return EXIT_OK


def add_execute_command(sub: argparse._SubParsersAction) -> None:
    """Register ``execute`` on the ``stamp`` parser."""
    execute_ = sub.add_parser(
        "execute", help="execute a problem's policy on a simulated robot while it is refined",
        description="Open an execution of a problem on a stamp serve and drive a PyBullet "
                    "simulation of its robot along the policy, in real time (scaled by "
                    "--speed), drawing outcomes with their probabilities; prints the time "
                    "waited for planning, the time executing, and whether it reached the goal.")
    execute_.add_argument("id", help="the problem's id (stamp submit prints it)")
    execute_.add_argument("--simulate", action="store_true",
                          help="drive a PyBullet simulation of the problem's scene (required)")
    execute_.add_argument("--start-at", type=_start_at, default=0.6, metavar="X",
                          help="start acting once the coverage is X (default 0.6)")
    execute_.add_argument("--whole-policy", action="store_true",
                          help="keep refining the branches the robot can no longer reach")
    execute_.add_argument("--seed", type=non_negative_int, default=0,
                          help="seed of the outcomes drawn (default 0)")
    execute_.add_argument("--speed", type=_speed, default=1.0,
                          help="times the robot's real speed (default 1; e.g. 1000 in tests)")
    execute_.add_argument("--time-limit", type=positive_float, default=math.inf, metavar="S",
                          help="give up after S seconds (exit code 3)")
    execute_.add_argument("--out", metavar="FILE",
                          help="draw the executed run: a .gif, or .png (numbered frames)")
    execute_.add_argument("--json", action="store_true", help="print one JSON object")
    execute_.add_argument("--server", metavar="URL",
                          help=f"the service (default $STAMP_SERVER, else {DEFAULT_SERVER})")
    execute_.add_argument("--token", help="its bearer token (default $STAMP_TOKEN)")
    execute_.set_defaults(run=_cmd_execute)
