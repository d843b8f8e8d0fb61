; gamble (once): with 0.5 add (a) and, inside that branch, with 0.4 also (b).
; finish: from (a) without (b), 0.5 chance of (b), retryable.
(define (domain nested)
  (:requirements :strips :negative-preconditions :probabilistic-effects)
  (:predicates (ready) (used) (a) (b))
  (:action gamble
    :parameters ()
    :precondition (and (ready) (not (used)))
    :effect (and (used)
                 (probabilistic 0.5 (and (a) (probabilistic 0.4 (b))))))
  (:action finish
    :parameters ()
    :precondition (and (a) (not (b)))
    :effect (probabilistic 0.5 (b))))
