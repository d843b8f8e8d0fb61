"""Work around a plado 0.1.6 bug with conditional effects inside probabilistic outcomes.

What goes wrong: ``plado.semantics.successor_generator.ActionSuccessorGenerator.
_collect_outcomes`` handles an outcome that has both unconditional atomic effects and
conditional (``when``) ones by adding it *twice* (once with the unconditional effects
alone, once with both), and then drops every later outcome of the same probabilistic
effect that has unconditional effects (it checks "is there already an outcome for this
instance" instead of "for this outcome"). The missing probability mass becomes an empty
outcome. Example: ``(and (done) (probabilistic 0.4 (when (armed) (not (ok)))))`` from a
state with ``armed`` and ``ok`` yields ``{done ok}: 0.4, {done}: 0.4, {ok}: 0.2`` instead of
``{done ok}: 0.6, {done}: 0.4``. Plado's normaliser moves the unconditional ``done`` into
every outcome, so any action mixing plain effects with ``probabilistic``/``when`` is hit:
ippc2008/ex-blocksworld comes out at goal probability 0.5 instead of 0.9 on p01.

Why patch rather than skip: the benchmark's reference must compute the same MDP as the
PPDDL file, or neither its values nor its times mean anything. :func:`apply` replaces the
one method; everything else (parsing, grounding, scikit-decide, LRTDP) is untouched.
Actions without conditional effects take plado's other code path and are not affected.
"""

from __future__ import annotations

from typing import Any

_applied = False


def _collect_outcomes_fixed(self: Any, state: Any, grounding: tuple[int, ...]) -> list:
    """``ActionSuccessorGenerator._collect_outcomes`` with each outcome added exactly once."""
    from plado.utils import is_zero

    assert self.evaluator is not None
    atoms, fluents = self.task.prepare_for_query(state.atoms, state.fluents)
    for obj in grounding:
        atoms.append(set([tuple([obj])]))
    atoms.extend((set() for _ in range(self.action.effect.num_atomic_effects)))
    model = self.evaluator(atoms, fluents)
    result: list = []
    k = 0
    for peff in self.action.effect.effects:
        # one independent probabilistic effect per assignment of its universal variables
        outcomes: dict[tuple[int, ...], list] = {}
        for prob, out in peff.outcomes:
            certain_effs = []
            param_effs: dict[tuple[int, ...], list] = {}
            for eff in out:
                if k < len(self.always_effects) and self.always_effects[k] == eff.idx:
                    certain_effs.append(eff.effect.instantiate(grounding, state))
                    k += 1
                else:
                    for params in model[self.effect_relation + eff.idx]:
                        extgrnd = grounding + params
                        aparams = params[: len(peff.parameters)]
                        if aparams not in param_effs:
                            try:
                                param_effs[aparams] = [prob.evaluate(extgrnd, state.fluents), []]
                            except KeyError:
                                param_effs[aparams] = [None, []]
                        param_effs[aparams][1].append(eff.effect.instantiate(extgrnd, state))
            # the un-parameterised instance: unconditional + satisfied conditional effects
            unparam = param_effs.pop(tuple(), None)
            if certain_effs or unparam is not None:
                effs = list(certain_effs)
                if unparam is not None:
                    pval = unparam[0]
                    effs.extend(unparam[1])
                else:
                    try:
                        pval = prob.evaluate(grounding, state.fluents)
                    except KeyError:
                        pval = None
                if pval is not None and not is_zero(pval):
                    outcomes.setdefault(tuple(), []).append((pval, effs))
            for aparams, (pval, effs) in param_effs.items():
                if pval is not None and not is_zero(pval):
                    outcomes.setdefault(aparams, []).append((pval, effs))
        for outs in outcomes.values():
            result = self._merge(result, outs)
    return result


def apply() -> None:
    """Install the fixed method on plado's ``ActionSuccessorGenerator`` (idempotent)."""
    global _applied
    if _applied:
        return
    from plado.semantics.successor_generator import ActionSuccessorGenerator

    ActionSuccessorGenerator._collect_outcomes = _collect_outcomes_fixed
    _applied = True
