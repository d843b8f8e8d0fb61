"""How ``stamp`` finds the installed domains: the ``stamp.domains`` entry-point group holds each
domain's abstract side (a :class:`common.problem.Domain`), the ``stamp.refiners`` group its
geometric side (a refiner factory, loaded by workers only). What a domain and a problem are is
:mod:`common.problem`'s."""

from __future__ import annotations

from importlib.metadata import entry_points

from common.problem import Domain, DomainError

DOMAINS_GROUP = "stamp.domains"
"""Entry-point group of the abstract sides (:class:`~common.problem.Domain` objects)."""
REFINERS_GROUP = "stamp.refiners"
"""Entry-point group of the geometric sides (refiner factories, loaded by workers only)."""


def installed_domains() -> dict[str, Domain]:
    """The domains registered in the ``stamp.domains`` entry-point group, by name."""
    found: dict[str, Domain] = {}
    for ep in entry_points(group=DOMAINS_GROUP):
        domain = ep.load()
        if not isinstance(domain, Domain):
            raise DomainError(f"entry point {ep.name!r} ({ep.value}) is not a stamp Domain")
        found[domain.name] = domain
    return dict(sorted(found.items()))


def get_domain(name: str) -> Domain:
    """The installed domain ``name``; :class:`DomainError` naming the installed ones if none.
    Only that entry point is loaded, so a broken third-party domain breaks only itself."""
    for ep in entry_points(group=DOMAINS_GROUP, name=name):
        domain = ep.load()
        if not isinstance(domain, Domain) or domain.name != name:
            raise DomainError(f"entry point {name!r} ({ep.value}) is not the stamp Domain {name!r}")
        return domain
    known = ", ".join(sorted(ep.name for ep in entry_points(group=DOMAINS_GROUP)))
    raise DomainError(f"unknown domain {name!r} (domains: {known or 'none installed'})")
