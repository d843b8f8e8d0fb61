; Probabilities 0.6 + 0.5 = 1.1 > 1 in the probabilistic effect on line 9.
(define (domain retry)
  (:requirements :strips :negative-preconditions :probabilistic-effects)
  (:predicates (coin) (done))
  (:action flip
    :parameters ()
    :precondition (and (coin) (not (done)))
    :effect (and (coin)
                 (probabilistic 0.6 (done) 0.5 (not (coin))))))
