; Domain and problem in one file.
; step-up:  0.5 reach (half), else nothing.
; step-top: from (half), 0.8 reach (top), 0.2 slip back (lose (half)).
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

(define (problem ladder-1)
  (:domain ladder)
  (:init (ladder))
  (:goal (top)))
