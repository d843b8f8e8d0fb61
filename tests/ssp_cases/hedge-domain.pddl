; gamble: 0.6 arrive, else stay at start (can be retried).
; walk-1 then walk-2: a sure two-step path.
(define (domain hedge)
  (:requirements :strips :probabilistic-effects)
  (:predicates (at-start) (at-mid) (arrived))
  (:action gamble
    :parameters ()
    :precondition (at-start)
    :effect (probabilistic 0.6 (and (not (at-start)) (arrived))))
  (:action walk-1
    :parameters ()
    :precondition (at-start)
    :effect (and (not (at-start)) (at-mid)))
  (:action walk-2
    :parameters ()
    :precondition (at-mid)
    :effect (and (not (at-mid)) (arrived))))
