; work deletes and adds (p) in the same effect: the add wins, so (p) stays true.
(define (domain toggle)
  (:requirements :strips :negative-preconditions)
  (:predicates (p) (done))
  (:action work
    :parameters ()
    :precondition (and (p) (not (done)))
    :effect (and (not (p)) (p) (done)))
  (:action restore
    :parameters ()
    :precondition (not (p))
    :effect (p)))
