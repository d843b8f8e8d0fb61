; Deterministic moves along a graph of locations.
(define (domain chain)
  (:requirements :strips :typing)
  (:types loc)
  (:predicates (at ?l - loc) (next ?a ?b - loc))
  (:action move
    :parameters (?from ?to - loc)
    :precondition (and (at ?from) (next ?from ?to))
    :effect (and (not (at ?from)) (at ?to))))
