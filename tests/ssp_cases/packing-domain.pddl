; Quantified / disjunctive / implicative preconditions.
(define (domain packing)
  (:requirements :strips :typing :negative-preconditions :disjunctive-preconditions
                 :existential-preconditions :universal-preconditions)
  (:types item)
  (:predicates (red ?x - item) (heavy ?x - item) (fragile ?x - item)
               (packed ?x - item) (sealed) (prepared) (ready))
  ; an item can be packed if it is red or light
  (:action pack
    :parameters (?x - item)
    :precondition (and (not (packed ?x)) (or (red ?x) (not (heavy ?x))))
    :effect (packed ?x))
  ; the box can be sealed once every fragile item is packed
  (:action seal
    :parameters ()
    :precondition (and (not (sealed))
                       (forall (?x - item) (imply (fragile ?x) (packed ?x))))
    :effect (sealed))
  (:action prepare
    :parameters ()
    :precondition (not (prepared))
    :effect (prepared))
  ; announcing needs some packed heavy item
  (:action announce
    :parameters ()
    :precondition (and (prepared) (exists (?x - item) (and (packed ?x) (heavy ?x))))
    :effect (ready)))
