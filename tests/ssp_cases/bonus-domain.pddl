; Rewards only: every action still costs 1.
; direct: 1 step, reward 5.  visit-shop + leave-shop: 2 steps, reward 50 each.
(define (domain bonus)
  (:requirements :strips :rewards)
  (:predicates (at-start) (at-shop) (at-end))
  (:action direct
    :parameters ()
    :precondition (at-start)
    :effect (and (not (at-start)) (at-end) (increase (reward) 5)))
  (:action visit-shop
    :parameters ()
    :precondition (at-start)
    :effect (and (not (at-start)) (at-shop) (increase (reward) 50)))
  (:action leave-shop
    :parameters ()
    :precondition (at-shop)
    :effect (and (not (at-shop)) (at-end) (increase (reward) 50))))
