"""Views of a policy file for the dashboard: its DAG without the motions."""

from __future__ import annotations

from collections import deque
from typing import Any


def dag_view(policy: dict[str, Any]) -> dict[str, Any]:
    """The nodes (id, depth from the root, leaf kind or ``None``, the action when refined) and
    edges (parent, child, action, outcome, probability, refined) of a ``stamp-policy/2``
    file's plain form, and its coverage."""
    nodes = {n["id"]: n for n in policy["nodes"]}
    depth = {policy["root"]: 0}
    todo = deque([policy["root"]])
    while todo:
        node = nodes[todo.popleft()]
        for outcome in (node["edge"] or {}).get("outcomes", ()):
            if outcome["child"] not in depth:
                depth[outcome["child"]] = depth[node["id"]] + 1
                todo.append(outcome["child"])
    out_nodes, edges = [], []
    for node in policy["nodes"]:
        edge = node["edge"]
        out_nodes.append({"id": node["id"], "depth": depth.get(node["id"]), "leaf": node["leaf"],
                          "action": None if edge is None else edge["name"]})
        for outcome in (edge or {}).get("outcomes", ()):
            edges.append({"from": node["id"], "to": outcome["child"], "action": edge["name"],
                          "outcome": outcome["name"], "probability": outcome["probability"],
                          "refined": bool(edge["refined"])})
    stats = policy.get("stats", {})
    return {"root": policy["root"], "nodes": out_nodes, "edges": edges,
            "coverage": stats.get("coverage"), "status": stats.get("status")}
