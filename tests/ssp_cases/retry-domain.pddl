; One action that succeeds with probability 0.25; otherwise nothing happens.
(define (domain retry)
  (:requirements :strips :negative-preconditions :probabilistic-effects)
  (:predicates (coin) (done))
  (:action flip
    :parameters ()
    :precondition (and (coin) (not (done)))
    :effect (probabilistic 0.25 (done))))
