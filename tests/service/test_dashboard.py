"""The dashboard in a real browser: Playwright driving Debian's Chromium against a real
``stamp serve`` (workers and all). The page must follow a solve live (chart, status, scene,
DAG, workers, problems), ask for the token when the service has one, and never reach for any
host but the service."""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.service.server import Server

pytestmark = pytest.mark.slow

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
SOLVE_TIMEOUT_MS = 90_000
UI_TIMEOUT_MS = 15_000
MAX_DAG_NODES = 400
"""The most nodes the page draws (dag.js: MAX_DAG_NODES)."""


def _unavailable(reason: str) -> None:
    """Skip without a browser; but under CI=true the browser must be there."""
    if os.environ.get("CI") == "true":
        pytest.fail(f"{reason} (CI=true: the dashboard test must run)")
    pytest.skip(reason)


@pytest.fixture
def browser() -> Iterator[Any]:
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _unavailable("playwright is not installed (pip install playwright)")
    if not CHROMIUM.exists():
        _unavailable(f"{CHROMIUM} is missing (apt-get install -y chromium)")
    with sync_playwright() as playwright:
        chromium = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS,
                                              timeout=60_000)
        try:
            yield chromium
        finally:
            chromium.close()


class Page:
    """A fresh browser context and page that records its requests, responses and errors."""

    def __init__(self, browser: Any) -> None:
        self.context = browser.new_context(viewport={"width": 1440, "height": 1000})
        self.context.set_default_timeout(UI_TIMEOUT_MS)
        self.page = self.context.new_page()
        self.requests: list[str] = []
        self.responses: list[tuple[str, int]] = []
        self.errors: list[str] = []
        self.page.on("request", lambda request: self.requests.append(request.url))
        self.page.on("response", lambda r: self.responses.append((r.url, r.status)))
        self.page.on("pageerror", lambda error: self.errors.append(str(error)))

    def count(self, selector: str) -> int:
        return self.page.locator(selector).count()

    def check_clean(self, server: Server) -> None:
        """No uncaught script error, and no request to anything but the server (a data: URL,
        the inline favicon, goes nowhere)."""
        assert not self.errors, self.errors
        assert self.requests
        foreign = [url for url in self.requests
                   if not url.startswith(server.url + "/") and not url.startswith("data:")]
        assert not foreign, foreign

    def close(self) -> None:
        self.context.close()


def test_dashboard_follows_a_solve(browser: Any, tmp_path: Path) -> None:
    from playwright.sync_api import expect

    with Server(tmp_path / "stamp.db", workers=2) as server:
        problem_id = server.submit(domain="cluttered_table", problem="clear-delicate-5", seed=1,
                                   time_limit=120)
        view = Page(browser)
        page = view.page
        try:
            page.goto(f"{server.url}/#problem={problem_id}")
            expect(page.locator("#status")).to_have_text(re.compile(r"queued|running|solved"))
            expect(page.locator("#problems").locator(f'[data-id="{problem_id}"]')).to_be_visible()
            expect(page.locator("#workers [data-worker]")).to_have_count(2)

            # the coverage chart fills in while it runs, and the stream brings the end
            page.wait_for_function(
                "document.querySelector('#coverage-chart').dataset.points > 1",
                timeout=SOLVE_TIMEOUT_MS)
            expect(page.locator("#status")).to_have_text("solved", timeout=SOLVE_TIMEOUT_MS)
            expect(page.locator("#stream-state")).to_have_text("ended")
            points = int(page.locator("#coverage-chart").get_attribute("data-points"))
            assert points > 1
            marks = view.count("#coverage-chart circle.point")
            assert marks == points if points <= 400 else 0 < marks <= 401  # thinned past 400
            expect(page.locator("#fact-coverage")).to_have_text("100.0 %")
            ended = server.wait_ended(problem_id, timeout=10)
            assert ended["status"] == "solved"
            expect(page.locator("#fact-paths")).to_have_text(
                f"{ended['refined_paths']} / {ended['total_paths']}")

            # the scene: one shape per body, named after it
            scene = server.get(f"/v1/problems/{problem_id}/scene").json()
            names = sorted(body["name"] for body in scene["bodies"])
            expect(page.locator("#scene .body")).to_have_count(len(names))
            drawn = page.eval_on_selector_all("#scene .body", "els => els.map(e => e.dataset.body)")
            assert sorted(drawn) == names
            assert view.count("#scene .robot") == 1

            # the DAG, redrawn at the end: every node (up to the cap), refined edges, goal leaves
            dag = server.get(f"/v1/problems/{problem_id}/dag").json()
            reachable = [n for n in dag["nodes"] if n["depth"] is not None]
            shown = min(len(reachable), MAX_DAG_NODES)
            expect(page.locator("#dag .node")).to_have_count(shown)
            assert view.count("#dag .edge.refined") >= 1
            if shown == len(reachable):
                goals = sum(n["leaf"] == "goal" for n in reachable)
                assert goals > 0
                assert view.count("#dag .node.goal") == goals
            assert page.locator("#dag .node.root title").text_content().strip()

            # the problems list shows it solved
            row = page.locator("#problems").locator(f'[data-id="{problem_id}"]')
            expect(row.locator(".status")).to_have_text("solved")
            expect(row).to_have_class(re.compile(r"\bselected\b"))

            shot = tmp_path / "dashboard.png"
            page.screenshot(path=str(shot), full_page=True)
            assert shot.exists() and shot.stat().st_size > 0
            view.check_clean(server)
        finally:
            view.close()


def test_dashboard_asks_for_the_token(browser: Any, tmp_path: Path) -> None:
    from playwright.sync_api import expect

    with Server(tmp_path / "t.db", workers=1, token="s3cret") as server:
        problem_id = server.submit(domain="find_the_can", seed=1)
        assert server.wait_ended(problem_id, timeout=60)["status"] == "solved"
        # the static files need no token; the API does
        for path in ("/", "/static/app.js", "/static/style.css"):
            assert httpx.get(server.url + path, timeout=10).status_code == 200, path
        assert httpx.get(server.url + "/v1/problems", timeout=10).status_code == 401

        # without the token: the page loads, the list is refused, the token form shows
        first = Page(browser)
        try:
            first.page.goto(server.url + "/")
            expect(first.page.locator("#token-form")).to_be_visible()
            expect(first.page.locator("#message")).to_contain_text("token")
            assert first.count("#problems [data-id]") == 0
            assert any("/v1/problems" in url and status == 401
                       for url, status in first.responses), first.responses
            # given through the form, it is used (and kept for the tab)
            first.page.fill("#token-input", "s3cret")
            first.page.click("#token-form button")
            row = first.page.locator("#problems").locator(f'[data-id="{problem_id}"]')
            expect(row.locator(".status")).to_have_text("solved")
            expect(first.page.locator("#token-form")).to_be_hidden()
            first.page.reload()
            expect(row.locator(".status")).to_have_text("solved")
            first.check_clean(server)
        finally:
            first.close()

        # with the token in the URL fragment: everything loads, the newest problem selected
        second = Page(browser)
        page = second.page
        try:
            page.goto(server.url + "/#token=s3cret")
            row = page.locator("#problems").locator(f'[data-id="{problem_id}"]')
            expect(row.locator(".status")).to_have_text("solved")
            expect(page.locator("#status")).to_have_text("solved")
            expect(page.locator("#token-form")).to_be_hidden()
            expect(page.locator("#workers [data-worker]")).to_have_count(1)
            expect(page.locator("#dag .edge.refined").first).to_be_attached()
            assert "s3cret" not in page.url  # taken out of the address bar
            assert not any(status == 401 for _, status in second.responses), second.responses
            second.check_clean(server)
        finally:
            second.close()


def test_dashboard_resumes_the_event_stream(browser: Any, tmp_path: Path) -> None:
    """A stream that ends before ``done`` is resumed after the last whole event's id; the
    page's parser copes with CRLF, comments, multi-line data and an unfinished last event."""
    from playwright.sync_api import expect

    with Server(tmp_path / "r.db", workers=1) as server:
        problem_id = server.submit(domain="find_the_can", seed=1)
        assert server.wait_ended(problem_id, timeout=60)["status"] == "solved"
        # event 1 of every problem is its first status, "queued"; the one after it is cut off
        cut = ('event: status\r\ndata: {"status":\r\ndata:  "queued", "t": 0}\r\nid: 1\r\n\r\n'
               ': keep-alive\r\n\r\n'
               'event: status\r\ndata: {"status": "running", "t": 0}\r\nid: 99\r\n')
        served: list[str] = []

        def events(route: Any) -> None:
            served.append(route.request.headers.get("last-event-id", ""))
            if len(served) == 1:
                route.fulfill(status=200, body=cut, headers={
                    "content-type": "text/event-stream", "cache-control": "no-cache"})
            else:
                route.continue_()

        view = Page(browser)
        page = view.page
        try:
            page.route(f"**/v1/problems/{problem_id}/events", events)
            page.goto(f"{server.url}/#problem={problem_id}")
            expect(page.locator("#stream-state")).to_have_text("ended")
            expect(page.locator("#status")).to_have_text("solved")
            assert served == ["", "1"], served
            assert int(page.locator("#coverage-chart").get_attribute("data-points")) > 1
            view.check_clean(server)
        finally:
            view.close()
