; pack only ever adds (packed ?x); nothing is ever deleted.
(define (domain sticky)
  (:requirements :strips :typing :negative-preconditions)
  (:types item)
  (:predicates (packed ?x - item))
  (:action pack
    :parameters (?x - item)
    :precondition (not (packed ?x))
    :effect (packed ?x)))
