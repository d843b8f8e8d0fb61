; Syntax error: one closing parenthesis too many.
; The domain is complete at the end of line 9; the stray one is on line 10.
(define (domain retry)
  (:requirements :strips :negative-preconditions :probabilistic-effects)
  (:predicates (coin) (done))
  (:action flip
    :parameters ()
    :precondition (and (coin) (not (done)))
    :effect (probabilistic 0.25 (done))))
   )
