; Arity mismatch: `located` takes 1 argument, used with 2 on line 9.
(define (domain walker)
  (:requirements :strips :typing)
  (:types spot)
  (:predicates (located ?s - spot) (adjacent ?a ?b - spot))
  (:action step
    :parameters (?from ?to - spot)
    :precondition (and (located ?from) (adjacent ?from ?to))
    :effect (and (not (located ?from)) (located ?to ?from))))
