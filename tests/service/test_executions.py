"""Executions over HTTP against a real ``stamp serve``: a robot starts acting once coverage
reaches its threshold, follows the outcomes it observes (the unlikely ones, into the branches
refined last), waits where a node is not refined yet, and reaches the goal; what the model does
not predict is refused with 409 and nothing lost."""

from __future__ import annotations

import time

import pytest

from tests.service.server import Server

pytestmark = pytest.mark.slow


def _drive(server: Server, eid: str, answer: dict, choose) -> tuple[dict, list[dict]]:
    """Follow the execution to its end, observing ``choose(outcomes)`` at every action; the
    last answer and every answer seen."""
    seen = [answer]
    deadline = time.monotonic() + 120
    while answer["status"] != "done":
        assert time.monotonic() < deadline, answer
        if answer["status"] == "waiting":
            reply = server.get(f"/v1/executions/{eid}/next", params={"wait": 5})
        else:
            # No waiting in the observation itself: a node not refined yet answers 202 at once.
            reply = server.post(f"/v1/executions/{eid}/observe",
                                json={"outcome": choose(answer["outcomes"]), "wait": 0})
        assert reply.status_code in (200, 202), reply.text
        assert (reply.status_code == 202) == (reply.json()["status"] == "waiting")
        answer = reply.json()
        seen.append(answer)
    return answer, seen


def test_a_robot_acts_from_a_partial_policy_along_unlikely_outcomes_to_the_goal(tmp_path):
    with Server(tmp_path / "stamp.db", workers=2) as server:
        problem = server.submit(domain="cluttered_table", problem="clear-delicate-6", seed=1,
                                time_limit=120)
        created = server.post(f"/v1/problems/{problem}/executions", json={"start_at": 0.3})
        assert created.status_code == 201, created.text
        eid = created.json()["id"]
        assert created.headers["location"] == f"/v1/executions/{eid}"
        first = server.get(f"/v1/executions/{eid}/next", params={"wait": 60})
        assert first.status_code == 200 and first.json()["status"] == "act", first.text
        start = server.get(f"/v1/executions/{eid}").json()
        # It started once a third was covered, long before all of it was.
        assert 0.3 <= start["coverage_at_start"] < 1.0
        step = first.json()
        assert step["action"]["schema"] == "pick" and step["segments"] and step["state"]
        # An outcome the model does not predict is refused, and the execution is unchanged.
        wrong = server.post(f"/v1/executions/{eid}/observe", json={"outcome": "exploded"})
        assert wrong.status_code == 409
        assert "'exploded' is not one the model predicts" in wrong.json()["detail"]
        assert "ok, crushed" in wrong.json()["detail"]
        assert server.get(f"/v1/executions/{eid}").json()["history"] == []
        # The least likely outcome each time: every pick leaves its can intact (0.1), the
        # branch the p/c order refines last.
        last, seen = _drive(server, eid, step,
                            lambda outcomes: min(outcomes, key=lambda o: o["probability"])["name"])
        assert last["reached_goal"] is True and last["leaf"] == "goal"
        view = server.get(f"/v1/executions/{eid}").json()
        assert view["status"] == "done" and view["reached_goal"] is True
        history = view["history"]
        assert len(history) == 12  # six picks and six places
        assert [h["outcome"] for h in history[0::2]] == ["ok"] * 6
        assert all(h["action"].startswith("(pick") for h in history[0::2])
        assert [h["child"] for h in history[:-1]] == [h["node"] for h in history[1:]]
        acted = [a["node"] for a in seen if a["status"] == "act"]
        assert acted == [h["node"] for h in history]
        # Where it waited, it said for which node, and the waits are in the history. It did
        # wait: the branch of an intact first can was not refined when the robot went into it.
        waited = [a for a in seen if a["status"] == "waiting"]
        assert waited and all(a["for"] == "refinement" and a["node"] is not None for a in waited)
        recorded = [w for w in view["waits"] if w["for"] == "refinement"]
        assert {w["node"] for w in recorded} == {a["node"] for a in waited}
        assert all(w["waited_s"] > 0 for w in recorded)
        assert view["waits"][0]["for"] == "coverage" and view["waits"][0]["node"] == 0
        # Nothing more to observe once it is done.
        late = server.post(f"/v1/executions/{eid}/observe", json={"outcome": "ok"})
        assert late.status_code == 409 and "has ended" in late.json()["detail"]
        # With the robot gone, the rest of the policy is refined: the problem solves whole.
        assert server.wait_ended(problem)["status"] == "solved"


def test_executions_on_a_finished_problem_and_bad_requests(tmp_path):
    with Server(tmp_path / "stamp.db", workers=1) as server:
        problem = server.submit(domain="find_the_can", seed=1, time_limit=60)
        assert server.wait_ended(problem)["status"] == "solved"
        time.sleep(0.5)  # its end stored: the execution reads the stored policy
        eids = [server.post(f"/v1/problems/{problem}/executions",
                            json={"start_at": 1.0}).json()["id"] for _ in range(2)]
        assert len(set(eids)) == 2
        for eid, pick in zip(eids, (max, min)):
            first = server.get(f"/v1/executions/{eid}/next").json()
            last, _ = _drive(server, eid, first,
                             lambda outcomes: pick(outcomes, key=lambda o: o["probability"])[
                                 "name"])
            assert last["reached_goal"] is True
        histories = [server.get(f"/v1/executions/{e}").json()["history"] for e in eids]
        assert histories[0] != histories[1]  # one found the can at once, one did not
        assert server.post("/v1/problems/nope/executions", json={}).status_code == 404
        assert server.get("/v1/executions/e999").status_code == 404
        assert server.get("/v1/executions/e999/next").status_code == 404
        assert server.post(f"/v1/problems/{problem}/executions",
                           json={"start_at": 0}).status_code == 422
        # Closing one stops it where it is: nothing more to observe, closing again is harmless.
        third = server.post(f"/v1/problems/{problem}/executions", json={}).json()["id"]
        assert server.get(f"/v1/executions/{third}/next").json()["status"] == "act"
        closed = server.delete(f"/v1/executions/{third}")
        assert closed.status_code == 200 and closed.json()["status"] == "done"
        assert closed.json()["leaf"] == "closed" and closed.json()["reached_goal"] is False
        assert server.post(f"/v1/executions/{third}/observe",
                           json={"outcome": "found"}).status_code == 409
        assert server.delete(f"/v1/executions/{third}").json()["leaf"] == "closed"
        assert server.delete("/v1/executions/e999").status_code == 404
        assert server.post(f"/v1/executions/{eids[0]}/observe",
                           json={"outcome": "ok", "extra": 1}).status_code == 422


def test_start_at_is_a_share_of_what_can_be_covered(tmp_path):
    """Aircraft-4's policy reaches the goal with probability below 0.9 (the sensor may miss
    every time, 0.1; and drifts may use up the horizon): a robot asking to start at 1.0 starts
    once all of what can be covered is."""
    with Server(tmp_path / "stamp.db", workers=2) as server:
        problem = server.submit(domain="aircraft_inspection", problem="aircraft-4", seed=1,
                                time_limit=120)
        eid = server.post(f"/v1/problems/{problem}/executions",
                          json={"start_at": 1.0}).json()["id"]
        step = server.get(f"/v1/executions/{eid}/next", params={"wait": 90})
        assert step.status_code == 200 and step.json()["status"] == "act", step.text
        start = server.get(f"/v1/executions/{eid}").json()["coverage_at_start"]
        ended = server.wait_ended(problem)
        assert ended["status"] == "solved" and 0.85 < ended["goal_probability"] < 0.9
        assert start == pytest.approx(ended["goal_probability"], abs=1e-9)
