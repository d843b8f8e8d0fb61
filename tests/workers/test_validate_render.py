"""``render`` draws a branch of a policy file with the software renderer, headless."""

from __future__ import annotations

import pytest

from common.pick_place import example_problem
from common.policy_file import policy_from_path
from common.refinement import Budget, RefinementJob
from workers.refine_path import refine_path
from workers.render import render_branch
from workers.render_camera import Camera
from workers.render_frames import RenderError
from workers.world_cache import WorldCache

SMALL = Camera(width=64, height=48)


@pytest.fixture(scope="module")
def policy():
    example = example_problem("can1", delicate=True)
    job = RefinementJob("render", "render", "pick_place", example.problem.scene, example.start,
                        example.steps, seed=1, budget=Budget(5, 20.0),
                        params=example.problem.params.to_plain())
    with WorldCache() as cache:
        result = refine_path(job, cache)
    assert result.refined
    return policy_from_path(job, result, goal=example.goal)


def test_gif_of_the_goal_branch(policy, tmp_path):
    from PIL import Image

    out = tmp_path / "run.gif"
    result = render_branch(policy, out, branch=0, camera=SMALL, max_frames=12)
    assert result.path == "n0 -ok-> n1 -ok-> n3" and result.files == (str(out),)
    assert 2 <= result.frames <= 12
    with Image.open(out) as image:
        assert image.size == (64, 48) and image.n_frames >= 2


def test_png_frames_of_the_crushed_branch(policy, tmp_path):
    result = render_branch(policy, tmp_path / "crushed.png", branch=1, camera=SMALL,
                           max_frames=4)
    assert result.frames == 4
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == [f"crushed_{i:04d}.png" for i in range(4)]
    first = (tmp_path / names[0]).read_bytes()
    assert first.startswith(b"\x89PNG\r\n\x1a\n")
    # Different frames: the robot moves.
    assert first != (tmp_path / names[-1]).read_bytes()


def test_no_such_branch(policy, tmp_path):
    with pytest.raises(RenderError, match="2 branch"):
        render_branch(policy, tmp_path / "x.gif", branch=2, camera=SMALL)
