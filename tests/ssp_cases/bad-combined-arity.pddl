; Domain and problem in one file; the problem's goal uses `half` with an
; argument although it has none (line 19).
(define (domain ladder)
  (:requirements :strips :negative-preconditions :probabilistic-effects)
  (:predicates (ladder) (half) (top))
  (:action step-up
    :parameters ()
    :precondition (and (ladder) (not (half)) (not (top)))
    :effect (probabilistic 0.5 (half)))
  (:action step-top
    :parameters ()
    :precondition (and (half) (not (top)))
    :effect (probabilistic 0.8 (top) 0.2 (not (half)))))

(define (problem ladder-bad)
  (:domain ladder)
  (:objects rung)
  (:init (ladder))
  (:goal (and (top) (half rung))))
