; press: sets (done); breaks the board if (armed), cleans it if not armed.
(define (domain switchboard)
  (:requirements :strips :negative-preconditions :conditional-effects)
  (:predicates (panel) (armed) (done) (clean) (broken))
  (:action press
    :parameters ()
    :precondition (and (panel) (not (done)))
    :effect (and (done)
                 (when (armed) (broken))
                 (when (not (armed)) (clean))))
  (:action disarm
    :parameters ()
    :precondition (armed)
    :effect (not (armed))))
