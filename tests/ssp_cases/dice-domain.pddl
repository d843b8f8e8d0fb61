; Rational probabilities.
; roll: 2/5 won, 1/5 lost (dead end), remaining 2/5 nothing.
; bet:  1/3 won, remaining 2/3 nothing.
(define (domain dice)
  (:requirements :strips :negative-preconditions :probabilistic-effects)
  (:predicates (may-roll) (may-bet) (won) (lost))
  (:action roll
    :parameters ()
    :precondition (and (may-roll) (not (won)) (not (lost)))
    :effect (probabilistic 2/5 (won) 1/5 (lost)))
  (:action bet
    :parameters ()
    :precondition (and (may-bet) (not (won)) (not (lost)))
    :effect (probabilistic 1/3 (won))))
