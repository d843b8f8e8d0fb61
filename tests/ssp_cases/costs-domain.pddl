; Action costs via total-cost.
; cheap: cost 1, succeeds with 0.5 (else nothing), needs (cheap-ok).
; sure:  cost 3, always succeeds.
; risky: cost 1, 0.95 success, 0.05 broken (dead end), needs (bridge-open).
(define (domain costs)
  (:requirements :strips :negative-preconditions :probabilistic-effects :action-costs)
  (:predicates (cheap-ok) (bridge-open) (done) (broken))
  (:functions (total-cost) - number)
  (:action cheap
    :parameters ()
    :precondition (and (cheap-ok) (not (done)) (not (broken)))
    :effect (and (probabilistic 0.5 (done)) (increase (total-cost) 1)))
  (:action sure
    :parameters ()
    :precondition (and (not (done)) (not (broken)))
    :effect (and (done) (increase (total-cost) 3)))
  (:action risky
    :parameters ()
    :precondition (and (bridge-open) (not (done)) (not (broken)))
    :effect (and (probabilistic 0.95 (done) 0.05 (broken))
                 (increase (total-cost) 1))))
