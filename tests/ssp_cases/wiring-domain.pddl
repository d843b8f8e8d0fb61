; Both actions are one-shot (they set (used)).
; zap:   `when` inside `probabilistic`; it also deletes (charged), but the
;        `when` conditions are read in the state before the action.
; boost: `probabilistic` inside `when`.
(define (domain wiring)
  (:requirements :strips :negative-preconditions :conditional-effects :probabilistic-effects)
  (:predicates (present) (charged) (lit) (used))
  (:action zap
    :parameters ()
    :precondition (and (present) (not (used)))
    :effect (and (used) (not (charged))
                 (probabilistic 0.6 (when (charged) (lit))
                                0.4 (when (not (charged)) (lit)))))
  (:action boost
    :parameters ()
    :precondition (and (present) (not (used)))
    :effect (and (used)
                 (when (charged) (probabilistic 0.5 (lit)))
                 (when (not (charged)) (probabilistic 0.9 (lit))))))
