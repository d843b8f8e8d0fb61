; Undefined type `gizmo` in the parameters of `grab`, line 8.
(define (domain grabber)
  (:requirements :strips :typing)
  (:types thing)
  (:predicates (on-table ?x - thing) (in-hand ?x - thing))
  (:action grab
    :parameters (?x - thing
                 ?y - gizmo)
    :precondition (on-table ?x)
    :effect (and (not (on-table ?x)) (in-hand ?x))))
