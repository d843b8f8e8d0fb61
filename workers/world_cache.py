"""The worker's per-process cache of problem worlds: built once per problem key, then reused.

A refinement job names its problem (``problem_key``), carries the scene and the refiners'
parameters, and names the refiner library (``domain``). :meth:`WorldCache.get` returns the loaded
problem, building it on first use: a PyBullet world from the scene (in a DIRECT client of its
own) and the domain's refiners for it. A worker holds one cache and passes it to every
``refine_path`` call; nothing here is global.

- ``capacity`` bounds how many problems stay loaded (least recently used evicted; its client is
  disconnected). The default, 1, keeps one PyBullet client per process;
- a job whose key is cached but whose scene or params differ is a coordinator bug: the problem is
  rebuilt (and a warning logged) rather than refined in the wrong world;
- ``resolve(domain) -> RefinerFactory`` finds a domain's refiners; the default knows the
  built-in libraries (:data:`BUILTIN_REFINERS`), imported lazily. A deployment with more domains
  (their entry points) passes its own resolver; ``build(scene)`` can be replaced as well (tests
  inject lambda worlds).
"""

from __future__ import annotations

import importlib
import logging
from collections import OrderedDict
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Self

from common.refinement import RefinementJob
from common.scene import Scene
from workers.refiner import RefinerFactory, RefinerLibrary

log = logging.getLogger(__name__)

BUILTIN_REFINERS: Mapping[str, str] = {"pick_place": "workers.pick_place:make_refiners"}
"""Refiner libraries known without configuration: domain name -> ``module:factory``."""


class UnknownDomainError(LookupError):
    """A job names a refiner library this worker does not know."""


def known_refiners() -> dict[str, str]:
    """Refiner libraries this worker can load: the built-in ones and those registered in the
    ``stamp.refiners`` entry-point group (name -> ``module:factory``)."""
    from importlib.metadata import entry_points

    known = dict(BUILTIN_REFINERS)
    for ep in entry_points(group="stamp.refiners"):
        known[ep.name] = ep.value
    return known


def resolve_builtin(domain: str) -> RefinerFactory:
    """The factory of a known refiner library (see :func:`known_refiners`)."""
    known = known_refiners()
    target = known.get(domain)
    if target is None:
        raise UnknownDomainError(
            f"no refiners for domain {domain!r} (known: {', '.join(sorted(known))})"
        )
    module, _, name = target.partition(":")
    return getattr(importlib.import_module(module), name)


Built = tuple[Any, Callable[[], None]]
"""What ``build(scene)`` returns: the world and a function releasing it."""


def build_pybullet(scene: Scene) -> Built:
    """A PyBullet world for ``scene`` in a DIRECT client of its own, and its disconnect."""
    import pybullet as p

    from workers.world import build_world, connect

    client = connect()
    try:
        world = build_world(scene, client)
    except BaseException:
        p.disconnect(client)
        raise
    return world, lambda: p.disconnect(client)


@dataclass(frozen=True, eq=False)
class LoadedProblem:
    """A problem as the cache holds it: what it was built from, its world and its refiners."""

    problem_key: str
    domain: str
    scene: Scene
    params: tuple[tuple[str, Any], ...]
    world: Any
    refiners: RefinerLibrary
    release: Callable[[], None]


class WorldCache:
    """Loaded problems by key (see the module docstring). Use as a context manager or call
    :meth:`close` to disconnect every client."""

    def __init__(
        self,
        *,
        resolve: Callable[[str], RefinerFactory] = resolve_builtin,
        build: Callable[[Scene], Built] = build_pybullet,
        capacity: int = 1,
    ) -> None:
        if capacity < 1:
            raise ValueError("capacity must be at least 1")
        self._resolve = resolve
        self._build = build
        self._capacity = capacity
        self._loaded: OrderedDict[str, LoadedProblem] = OrderedDict()
        self.builds = 0
        """How many problems this cache has built (a measure of reuse)."""

    def get(self, job: RefinementJob) -> LoadedProblem:
        """The loaded problem of ``job``, built if it is not cached (or cached differently)."""
        key = job.problem_key
        loaded = self._loaded.get(key)
        if loaded is not None:
            same = (loaded.scene == job.scene and loaded.params == job.params
                    and loaded.domain == job.domain)
            if same:
                self._loaded.move_to_end(key)
                return loaded
            log.warning("problem %s: job %s brings another scene or params; rebuilding",
                        key, job.job_id)
            self._evict(key)
        factory = self._resolve(job.domain)
        while len(self._loaded) >= self._capacity:
            self._evict(next(iter(self._loaded)))
        world, release = self._build(job.scene)
        try:
            refiners = factory(world, job.params_dict)
        except BaseException:
            release()
            raise
        loaded = LoadedProblem(key, job.domain, job.scene, job.params, world, refiners, release)
        self._loaded[key] = loaded
        self.builds += 1
        log.info("problem %s: world built (%d bodies)", key, len(job.scene.bodies))
        return loaded

    def _evict(self, key: str) -> None:
        loaded = self._loaded.pop(key)
        loaded.release()

    def close(self) -> None:
        """Release every loaded problem."""
        while self._loaded:
            self._evict(next(iter(self._loaded)))

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __len__(self) -> int:
        return len(self._loaded)
