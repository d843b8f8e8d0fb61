; master-switch turns on every wired lamp (forall + when); flip-one turns on one lamp.
(define (domain lamps)
  (:requirements :strips :typing :negative-preconditions :conditional-effects
                 :universal-preconditions)
  (:types lamp)
  (:predicates (power) (on ?l - lamp) (wired ?l - lamp))
  (:action master-switch
    :parameters ()
    :precondition (power)
    :effect (forall (?l - lamp) (when (wired ?l) (on ?l))))
  (:action flip-one
    :parameters (?l - lamp)
    :precondition (not (on ?l))
    :effect (on ?l)))
