"""The HTTP API against a real ``stamp serve`` (uvicorn in a subprocess): every bad input gets
its 4xx with a detail naming what is wrong and changes nothing else; routes, pagination, the
OpenAPI document, tokens, and a property test finding no 5xx.

The server here has no workers and solves one problem at a time, so problems submitted stay
where the test puts them (the first one running, the others queued).
"""

from __future__ import annotations

import subprocess
import sys

import httpx
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from domains.registry import get_domain
from tests.service.server import ROOT, Server

pytestmark = pytest.mark.slow

QUICK = {"domain": "find_the_can", "seed": 1, "time_limit": 600}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    db = tmp_path_factory.mktemp("api") / "stamp.db"
    with Server(db, workers=0, extra=("--max-active", "1")) as running:
        yield running


def _total(server) -> int:
    return server.get("/v1/problems").json()["total"]


@pytest.mark.parametrize("body, loc, words", [
    ({"domain": "nope"}, ["body", "domain"], "unknown domain 'nope'"),
    ({"domain": "find_the_can", "problem": "lost"}, ["body", "problem"], "no problem 'lost'"),
    ({"domain": "cluttered_table", "params": {"bogus": 1}}, ["body", "params", "bogus"],
     "no parameter 'bogus'"),
    ({"domain": "cluttered_table", "params": {"n_cans": "many"}}, ["body", "params", "n_cans"],
     "not an integer"),
    ({"domain": "cluttered_table", "params": {"n_cans": 7.5}}, ["body", "params", "n_cans"],
     "not an integer"),
    ({"domain": "cluttered_table", "params": {"n_cans": 99}}, ["body", "params", "n_cans"],
     "not in 1..30"),
    ({"domain": "cluttered_table", "params": {"crush_probability": 1.0}},
     ["body", "params", "crush_probability"], "not in (0, 1)"),
    ({"domain": "cluttered_table", "params": {"task": "juggle"}}, ["body", "params", "task"],
     "not one of pick, clear"),
    ({"domain": "cluttered_table", "params": {"n_cans": 3}}, ["body", "params", "n_cans"],
     "not in 4..30"),
    ({"domain": "find_the_can", "seed": -1}, ["body", "seed"], "greater than or equal to 0"),
    ({"domain": "find_the_can", "time_limit": 0}, ["body", "time_limit"], "greater than 0"),
    ({"domain": "find_the_can", "target_coverage": 1.5}, ["body", "target_coverage"],
     "less than or equal to 1"),
    ({"domain": "find_the_can", "order": "sorted"}, ["body", "order"], "'pc' or 'random'"),
    ({"domain": "find_the_can", "priority": 0}, ["body", "priority"], "greater than 0"),
    ({"domain": "find_the_can", "colour": "red"}, ["body", "colour"], "Extra inputs"),
    ({"problem": "find-the-can"}, ["body", "domain"], "Field required"),
])
def test_a_refused_body_is_422_naming_the_field_and_stores_nothing(server, body, loc, words):
    before = _total(server)
    answer = server.post("/v1/problems", json=body)
    assert answer.status_code == 422, answer.text
    details = answer.json()["detail"]
    assert any(d["loc"] == loc and words in d["msg"] for d in details), details
    assert _total(server) == before


def test_a_body_that_is_not_json_is_422(server):
    answer = server.post("/v1/problems", content=b"{not json",
                         headers={"Content-Type": "application/json"})
    assert answer.status_code == 422 and answer.json()["detail"]


def test_a_body_over_one_mebibyte_is_413_declared_or_streamed(server):
    before = _total(server)
    big = b'{"domain": "find_the_can", "pad": "' + b"x" * (1024 * 1024) + b'"}'
    answer = server.post("/v1/problems", content=big,
                         headers={"Content-Type": "application/json"})
    assert answer.status_code == 413 and "over 1048576 bytes" in answer.json()["detail"]

    def chunks():  # no Content-Length: the server counts as it reads
        for _ in range(20):
            yield b"x" * 65536

    streamed = server.post("/v1/problems", content=chunks(),
                           headers={"Content-Type": "application/json"})
    assert streamed.status_code == 413
    assert _total(server) == before


@pytest.mark.parametrize("method, path", [
    ("GET", "/v1/problems/nope"), ("DELETE", "/v1/problems/nope"),
    ("GET", "/v1/problems/nope/policy"), ("GET", "/v1/problems/nope/events"),
    ("GET", "/v1/problems/nope/scene"), ("GET", "/v1/problems/nope/dag"),
])
def test_an_unknown_problem_is_404_with_a_detail(server, method, path):
    answer = server.request(method, path)
    assert answer.status_code == 404 and answer.json()["detail"] == "Problem nope not found"


def test_a_queued_problem_has_no_policy_yet_and_an_ended_one_cannot_be_cancelled(server):
    first = server.submit(**QUICK)  # runs (no workers: until its time limit)
    second = server.submit(**QUICK)
    view = server.get(f"/v1/problems/{second}").json()
    assert view["status"] == "queued" and view["has_policy"] is False
    answer = server.get(f"/v1/problems/{second}/policy")
    assert answer.status_code == 409 and "no policy yet (queued)" in answer.json()["detail"]
    assert server.get(f"/v1/problems/{second}/dag").status_code == 409
    scene = server.get(f"/v1/problems/{second}/scene").json()
    assert scene == get_domain("find_the_can").build(seed=1).scene.to_plain()
    cancelled = server.delete(f"/v1/problems/{second}")
    assert cancelled.status_code == 200 and cancelled.json()["status"] == "cancelled"
    again = server.delete(f"/v1/problems/{second}")
    assert again.status_code == 409 and "already ended (cancelled)" in again.json()["detail"]
    # The first runs: its policy so far is the root, not refined (no workers).
    running = server.get(f"/v1/problems/{first}").json()
    assert running["status"] == "running"
    policy = server.get(f"/v1/problems/{first}/policy").json()
    assert policy["format"] == "stamp-policy/2" and policy["stats"]["coverage"] == 0.0
    assert server.delete(f"/v1/problems/{first}").json()["status"] == "cancelled"


def test_listing_filters_by_status_and_pages_newest_first(server):
    ids = [server.submit(**QUICK) for _ in range(3)]
    for problem_id in ids:
        server.delete(f"/v1/problems/{problem_id}")
    page = server.get("/v1/problems", params={"status": "cancelled", "limit": 2}).json()
    assert page["limit"] == 2 and page["offset"] == 0 and page["total"] >= 3
    assert [p["id"] for p in page["items"]] == ids[::-1][:2]
    rest = server.get("/v1/problems", params={"status": "cancelled", "limit": 2, "offset": 1})
    assert rest.json()["items"][0]["id"] == ids[1]
    assert all(p["status"] == "cancelled" for p in page["items"])
    for bad in ({"status": "sleeping"}, {"limit": 0}, {"offset": -1}, {"limit": 5000}):
        answer = server.get("/v1/problems", params=bad)
        assert answer.status_code == 422 and answer.json()["detail"][0]["loc"][0] == "query"


def test_created_problems_have_a_location_and_the_domain_s_own_name(server):
    answer = server.post("/v1/problems", json={"domain": "cluttered_table",
                                               "problem": "clear-delicate-4", "seed": 3})
    assert answer.status_code == 201
    created = answer.json()
    assert answer.headers["Location"] == f"/v1/problems/{created['id']}"
    assert created["request"]["problem"] == "clear-delicate-4"
    server.delete(f"/v1/problems/{created['id']}")


def test_domains_publish_their_parameter_schemas(server):
    domains = {d["name"]: d for d in server.get("/v1/domains").json()}
    assert set(domains) >= {"cluttered_table", "find_the_can"}
    params = {p["name"]: p["schema"] for p in domains["cluttered_table"]["parameters"]}
    assert params["n_cans"] == {"type": "integer", "default": 15, "minimum": 1, "maximum": 30,
                                "description": params["n_cans"]["description"]}
    assert params["crush_probability"]["exclusiveMaximum"] == 1.0
    assert params["task"]["enum"] == ["pick", "clear"]
    assert "clear-delicate-6" in [p["name"] for p in domains["cluttered_table"]["problems"]]


def test_the_openapi_document_lists_every_route(server):
    document = server.get("/openapi.json").json()
    paths = set(document["paths"])
    assert paths >= {"/v1/problems", "/v1/problems/{problem_id}",
                     "/v1/problems/{problem_id}/events", "/v1/problems/{problem_id}/policy",
                     "/v1/workers", "/v1/domains", "/healthz", "/readyz"}
    assert "delete" in document["paths"]["/v1/problems/{problem_id}"]
    assert server.get("/docs").status_code == 404  # no page that would load a CDN


@settings(max_examples=12, deadline=None, suppress_health_check=list(HealthCheck),
          derandomize=True)
@given(data=st.data())
def test_generated_requests_get_no_5xx(server, data):
    """schemathesis draws requests from the OpenAPI document, on known and unknown ids."""
    import schemathesis

    schema = schemathesis.openapi.from_url(server.url + "/openapi.json")
    known = [p["id"] for p in server.get("/v1/problems", params={"limit": 5}).json()["items"]]
    for result in schema.get_all_operations():
        operation = result.ok()
        case = data.draw(operation.as_strategy(), label=f"{operation.method} {operation.path}")
        if "problem_id" in (case.path_parameters or {}) and known and data.draw(st.booleans()):
            case.path_parameters["problem_id"] = data.draw(st.sampled_from(known))
        if operation.path.endswith("/events") or operation.method.upper() == "POST":
            continue  # a stream of a running problem never ends; bodies are the next test's
        answer = case.call(base_url=server.url, timeout=30)
        assert answer.status_code < 500, (operation.method, operation.path, answer.text)


@settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck),
          derandomize=True)
@given(data=st.data())
def test_generated_problem_bodies_get_201_or_a_4xx_never_a_5xx(server, data):
    import schemathesis

    schema = schemathesis.openapi.from_url(server.url + "/openapi.json")
    operation = schema["/v1/problems"]["POST"]
    case = data.draw(operation.as_strategy())
    answer = case.call(base_url=server.url, timeout=30)
    assert answer.status_code in (201, 413, 422), answer.text
    if answer.status_code == 201:  # it was valid: do not leave it running
        assert server.delete(f"/v1/problems/{answer.json()['id']}").status_code in (200, 409)


def test_public_http_needs_a_token(tmp_path):
    command = [sys.executable, "-m", "cli", "serve", "--http", "0.0.0.0:0", "--workers", "0",
               "--db", str(tmp_path / "x.db")]
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=30,
                          env={"PATH": "/usr/bin:/bin"})
    assert done.returncode == 2
    assert done.stderr.strip() == ("error: --http 0.0.0.0:0 is not a loopback address: give "
                                   "--token or set STAMP_TOKEN")
    assert not (tmp_path / "x.db").exists()


def test_with_a_token_every_route_but_healthz_needs_it(tmp_path):
    with Server(tmp_path / "t.db", workers=0, token="s3cret") as server:
        for path in ("/v1/problems", "/v1/workers", "/v1/domains", "/readyz", "/openapi.json",
                     "/v1/problems/x/events"):
            for headers in ({}, {"Authorization": "Bearer wrong"},
                            {"Authorization": "Basic czNjcmV0"}):
                answer = httpx.get(server.url + path, headers=headers, timeout=10)
                assert answer.status_code == 401, (path, headers)
                assert answer.headers["WWW-Authenticate"] == "Bearer"
            assert server.get(path).status_code in (200, 404)  # with the token
        assert httpx.get(server.url + "/healthz", timeout=10).status_code == 200
        refused = httpx.post(server.url + "/v1/problems", json=QUICK, timeout=10)
        assert refused.status_code == 401 and server.get("/v1/problems").json()["total"] == 0
