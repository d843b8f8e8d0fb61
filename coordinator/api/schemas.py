"""The HTTP API's bodies: ``...Create`` is what a client sends, ``...Public`` what it gets.

Field constraints here are the ones that do not depend on the domain; the domain's own
parameter schema (names, types, bounds: ``GET /v1/domains``) is checked when the problem is
built, and a refusal names the field as FastAPI's own validation errors do
(``["body", "params", "n_cans"]``).
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

ProblemStatus = Literal["queued", "running", "solved", "partial", "infeasible", "timeout",
                        "cancelled", "failed"]


class ProblemCreate(BaseModel):
    """A problem to solve: a domain's named problem (default: its first) and/or parameter
    values over it, a layout seed, and how to solve it."""

    model_config = ConfigDict(extra="forbid")

    domain: str = Field(min_length=1, max_length=100, description="a domain (GET /v1/domains)")
    problem: str | None = Field(default=None, min_length=1, max_length=100,
                                description="a named problem of the domain (default: its first)")
    params: dict[str, bool | int | float | str] | None = Field(
        default=None, description="parameter values over the named problem's")
    seed: int = Field(default=0, ge=0, le=2**31 - 1, description="layout and search seed")
    time_limit: float = Field(default=300.0, gt=0.0, le=7 * 24 * 3600.0,
                              description="seconds of solving (from its start) before timeout")
    target_coverage: float = Field(default=1.0, ge=0.0, le=1.0,
                                   description="stop once coverage reaches this")
    order: Literal["pc", "random"] = Field(default="pc", description="path order")
    cost: Literal["sum", "product"] = Field(default="sum", description="c of p/c")
    priority: float = Field(default=1.0, gt=0.0, le=1000.0,
                            description="weight in the fair share of workers")


class ProblemSummary(BaseModel):
    """A problem as listed."""

    id: str
    domain: str
    problem: str | None
    params: dict[str, Any]
    seed: int
    priority: float
    status: ProblemStatus
    created_at: float = Field(description="seconds since the epoch")
    started_at: float | None
    finished_at: float | None
    coverage: float = Field(description="probability covered by refined paths that reach the goal")
    goal_probability: float = Field(description="goal probability of the current policy")
    refined_paths: int
    total_paths: int
    prg_nodes: int
    refined_actions: int
    jobs_in_flight: int
    time_s: float = Field(description="seconds of solving so far (from its start)")
    worker_time_s: float = Field(description="seconds workers spent on its jobs")
    error: str | None
    has_policy: bool = Field(description="whether GET .../policy has a policy file to give")


class ProblemPublic(ProblemSummary):
    """One problem, with its coverage timeline and its request as submitted."""

    timeline: list[list[float]] = Field(description="[[seconds, coverage], ...]")
    request: dict[str, Any]


class ProblemPage(BaseModel):
    """A page of problems, newest first."""

    items: list[ProblemSummary]
    total: int
    limit: int
    offset: int


class WorkerPublic(BaseModel):
    """A worker the coordinator knows."""

    model_config = ConfigDict(extra="allow")

    worker_id: str
    host: str | None
    pid: int | None
    state: Literal["idle", "busy", "overdue", "elsewhere"] = Field(
        description="elsewhere: it holds another coordinator's job")
    problem: str | None = Field(description="the problem whose job it holds")
    job_id: str | None
    jobs_done: int
    busy_s: float = Field(description="seconds it has held jobs")
    joined_at: float
    refiners: list[str] | None


class ParameterPublic(BaseModel):
    name: str
    default: Any
    description: str
    choices: list[Any]
    schema_: dict[str, Any] = Field(alias="schema", serialization_alias="schema",
                                    description="the parameter as a JSON Schema")


class NamedProblemPublic(BaseModel):
    name: str
    params: dict[str, Any]
    description: str


class DomainPublic(BaseModel):
    name: str
    description: str
    parameters: list[ParameterPublic]
    problems: list[NamedProblemPublic]


class Health(BaseModel):
    status: Literal["ok", "unavailable"]
    workers: int | None = None
    problems: int | None = None
