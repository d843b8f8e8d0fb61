"""The worker's per-process cache of worlds: built once per scene, then reused by every job of
every problem that has that scene.

A refinement job names its scene by digest (``scene_digest``) and carries the scene itself unless
the coordinator knows this worker holds it; it also names the refiner library (``domain``) and
carries that library's parameters. :meth:`WorldCache.get` returns the loaded problem: the world of
the scene (a PyBullet world in a DIRECT client of its own, built on first use) and the domain's
refiners for it with those parameters (made once per ``(domain, params)`` on that world). A
worker holds one cache and passes it to every ``refine_path`` call; nothing here is global.

- ``capacity`` bounds how many worlds stay loaded: least recently used first out (its client is
  disconnected). :meth:`digests` says which are loaded, most recent last; workers report it with
  every answer, so the coordinator sends a scene only to a worker that lacks it;
- a job naming a scene the cache does not hold, without the scene, is :class:`MissingScene`;
- ``resolve(domain) -> RefinerFactory`` finds a domain's refiners; the default knows the
  built-in libraries (:data:`BUILTIN_REFINERS`) and the ``stamp.refiners`` entry points,
  imported lazily. ``build(scene)`` can be replaced as well (tests inject lambda worlds).
"""

from __future__ import annotations

import functools
import importlib
import logging
import os
from collections import OrderedDict
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Self

import msgpack

from common.refinement import RefinementJob
from common.scene import Scene
from workers.refiner import RefinerFactory, RefinerLibrary

log = logging.getLogger(__name__)

BUILTIN_REFINERS: Mapping[str, str] = {"pick_place": "workers.manip.pick_place:make_refiners"}
"""Refiner libraries known without configuration: domain name -> ``module:factory``."""
DEFAULT_CAPACITY = 8
"""Worlds a worker keeps loaded (a Panda world is a few MB): enough for the problems a service
solves at once to share every worker without rebuilding."""


class UnknownDomainError(LookupError):
    """A job names a refiner library this worker does not know."""


class MissingScene(LookupError):
    """A job names its scene by a digest this cache does not hold, and does not carry it."""

    def __init__(self, digest: str) -> None:
        super().__init__(f"scene {digest} is not loaded here and the job does not carry it")
        self.digest = digest


REFINERS_ENV = "STAMP_REFINERS"
"""Environment variable naming more refiner libraries, ``NAME=module:factory`` separated by
commas: a deployment (or a test) adds one without packaging it."""


def known_refiners() -> dict[str, str]:
    """Refiner libraries this worker can load: the built-in ones, those registered in the
    ``stamp.refiners`` entry-point group and those in :data:`REFINERS_ENV` (name ->
    ``module:factory``)."""
    known = dict(BUILTIN_REFINERS)
    known.update(_registered_refiners())
    extra = (part.strip() for part in os.environ.get(REFINERS_ENV, "").split(","))
    for item in filter(None, extra):
        name, sep, target = item.partition("=")
        if sep and name and ":" in target:
            known[name.strip()] = target.strip()
        else:
            log.warning("%s: %r is not NAME=module:factory; ignored", REFINERS_ENV, item)
    return known


@functools.cache
def _registered_refiners() -> dict[str, str]:
    """The ``stamp.refiners`` entry points, read once: scanning the installed distributions
    takes milliseconds, and what is installed does not change under a running worker."""
    from importlib.metadata import entry_points

    return {ep.name: ep.value for ep in entry_points(group="stamp.refiners")}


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


@dataclass(eq=False)
class _LoadedWorld:
    scene: Scene
    world: Any
    release: Callable[[], None]
    libraries: dict[tuple[str, bytes], RefinerLibrary] = field(default_factory=dict)
    """By refiner library and packed parameters."""


@dataclass(frozen=True, eq=False)
class LoadedProblem:
    """What a job runs in: its scene's world and its domain's refiners for it."""

    scene: Scene
    world: Any
    refiners: RefinerLibrary


class WorldCache:
    """Loaded worlds by scene digest (see the module docstring). Use as a context manager or
    call :meth:`close` to disconnect every client."""

    def __init__(
        self,
        *,
        resolve: Callable[[str], RefinerFactory] = resolve_builtin,
        build: Callable[[Scene], Built] = build_pybullet,
        capacity: int = DEFAULT_CAPACITY,
    ) -> None:
        if capacity < 1:
            raise ValueError("capacity must be at least 1")
        self._resolve = resolve
        self._build = build
        self._capacity = capacity
        self._loaded: OrderedDict[str, _LoadedWorld] = OrderedDict()
        self.builds = 0
        """How many worlds this cache has built (a measure of reuse)."""

    def get(self, job: RefinementJob) -> LoadedProblem:
        """The world and refiners of ``job``, built if they are not loaded;
        :class:`MissingScene` when the world is not loaded and the job does not carry its scene,
        :class:`UnknownDomainError` for an unknown refiner library."""
        digest = job.scene_digest
        loaded = self._loaded.get(digest)
        if loaded is None:
            if job.scene is None:
                raise MissingScene(digest)
            factory = self._resolve(job.domain)  # an unknown library builds nothing
            while len(self._loaded) >= self._capacity:
                self._evict(next(iter(self._loaded)))
            world, release = self._build(job.scene)
            loaded = self._loaded[digest] = _LoadedWorld(job.scene, world, release)
            self.builds += 1
            log.info("scene %s: world built for %s (%d bodies)", digest, job.problem_key,
                     len(job.scene.bodies))
        else:
            self._loaded.move_to_end(digest)
            factory = None
        library_key = (job.domain, msgpack.packb(job.params, use_bin_type=True))
        library = loaded.libraries.get(library_key)
        if library is None:
            factory = factory or self._resolve(job.domain)
            library = loaded.libraries[library_key] = factory(loaded.world, job.params_dict)
        return LoadedProblem(loaded.scene, loaded.world, library)

    def digests(self) -> tuple[str, ...]:
        """The scenes whose worlds are loaded, least recently used first."""
        return tuple(self._loaded)

    def _evict(self, digest: str) -> None:
        loaded = self._loaded.pop(digest)
        loaded.release()

    def close(self) -> None:
        """Release every loaded world."""
        while self._loaded:
            self._evict(next(iter(self._loaded)))

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __len__(self) -> int:
        return len(self._loaded)
