; Undefined predicate `holding` used in a precondition, line 9.
(define (domain grabber)
  (:requirements :strips :typing)
  (:types thing)
  (:predicates (on-table ?x - thing) (in-hand ?x - thing))
  (:action grab
    :parameters (?x - thing)
    :precondition (and (on-table ?x)
                       (in-hand ?x) (holding ?x))
    :effect (and (not (on-table ?x)) (in-hand ?x))))
