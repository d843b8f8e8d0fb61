; The abstract model of a small pick task, as stamp's coordinator sees it after two refinements
; failed: motion planning found the target can obstructed by two others, (obstructs c4 t) and
; (obstructs c2 t). Delicate cans are crushed by a grasp with probability 0.3; a crushed can must
; go to the bin, an intact one may be set aside. The target is delicate too, so its own grasp
; crushes it with probability 0.3 and the goal is lost: the best policy reaches it with 0.7.
(define (domain delicate-cans)
  (:requirements :typing :negative-preconditions :existential-preconditions
                 :universal-preconditions :conditional-effects :probabilistic-effects)
  (:types can)
  (:predicates (on-table ?c - can) (holding ?c - can) (hand-empty) (crushed ?c - can)
               (delicate ?c - can) (obstructs ?blocker - can ?c - can) (in-bin ?c - can)
               (aside ?c - can) (target ?c - can))
  (:action pick
    :parameters (?c - can)
    :precondition (and (hand-empty) (on-table ?c) (not (exists (?o - can) (obstructs ?o ?c))))
    :effect (and (not (hand-empty)) (not (on-table ?c)) (holding ?c)
                 (forall (?o - can) (not (obstructs ?c ?o)))
                 (when (delicate ?c) (probabilistic 0.3 (crushed ?c)))))
  (:action dispose
    :parameters (?c - can)
    :precondition (and (holding ?c) (crushed ?c))
    :effect (and (not (holding ?c)) (hand-empty) (in-bin ?c)))
  (:action set-aside
    :parameters (?c - can)
    :precondition (and (holding ?c) (not (crushed ?c)) (not (target ?c)))
    :effect (and (not (holding ?c)) (hand-empty) (aside ?c))))

(define (problem pick-target-behind-two)
  (:domain delicate-cans)
  (:objects t c1 c2 c3 c4 - can)
  (:init (hand-empty) (on-table t) (on-table c1) (on-table c2) (on-table c3) (on-table c4)
         (target t) (delicate t) (delicate c2) (obstructs c4 t) (obstructs c2 t))
  (:goal (exists (?c - can) (and (target ?c) (holding ?c) (not (crushed ?c))))))
