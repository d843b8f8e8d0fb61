; Unsupported requirement :durative-actions on line 4.
(define (domain retry)
  (:requirements :strips :negative-preconditions
                 :probabilistic-effects :durative-actions)
  (:predicates (coin) (done))
  (:action flip
    :parameters ()
    :precondition (and (coin) (not (done)))
    :effect (probabilistic 0.25 (done))))
