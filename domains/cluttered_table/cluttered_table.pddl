; The abstract model of stamp's cluttered-table domain (domains/cluttered_table/__init__.py says
; what it means). A Panda must hold the target can (the pick task) or take given cans off the
; table (the clear task: a placed can is (cleared ?c) until it is picked again); other cans may be
; in the way of a grasp's trajectory, which only refinement finds out: it reports
; (obstructs ?t ?o) facts, which the coordinator adds to the abstract state before replanning.
; A grasp of a delicate can crushes it with probability 0.5 in this file; the problem generator
; writes each instance's probability in its place. A crushed can may only go to the bin.
;
; Costs: pick 1, set a can down at the side 1, drop it in the bin 3.
(define (domain cluttered-table)
  (:requirements :typing :equality :negative-preconditions :disjunctive-preconditions
                 :existential-preconditions :universal-preconditions :conditional-effects
                 :probabilistic-effects :action-costs)
  (:types can grasp traj pose)
  (:constants pose_side pose_bin - pose)
  (:predicates (handempty) (holding ?c - can) (ontable ?c - can) (in-bin ?c - can)
               (cleared ?c - can) (crushed ?c - can) (delicate ?c - can)
               (obstructs ?t - traj ?o - can)
               (to-clear ?c - can) (after ?c - can ?o - can) (bystander ?c - can)
               (grasp-of ?g - grasp ?c - can) (pick-traj ?t - traj ?g - grasp)
               (place-traj ?t - traj ?c - can ?p - pose))
  (:functions (total-cost) - number)

  ; Grasp can ?c with grasp ?g, approaching along trajectory ?t, and lift it. A can that comes
  ; (after ?c ?o) another (the clear task's cans, in a fixed order) waits until ?o is cleared;
  ; a bystander (the clear task's clutter) is only picked while it is in some trajectory's way.
  (:action pick
    :parameters (?c - can ?g - grasp ?t - traj)
    :precondition (and (handempty) (ontable ?c) (grasp-of ?g ?c) (pick-traj ?t ?g)
                       (forall (?o - can) (not (obstructs ?t ?o)))
                       (forall (?o - can) (or (not (after ?c ?o)) (cleared ?o)))
                       (or (not (bystander ?c)) (exists (?u - traj) (obstructs ?u ?c))))
    :effect (and (not (handempty)) (not (ontable ?c)) (not (cleared ?c)) (holding ?c)
                 (increase (total-cost) 1)
                 (when (delicate ?c) (probabilistic 0.5 (crushed ?c)))))

  ; Set the held can ?c down at ?p (the side area or the bin), carried along trajectory ?t.
  ; Wherever it was, it obstructs nothing any more, and a can to clear is cleared.
  (:action place
    :parameters (?c - can ?p - pose ?t - traj)
    :precondition (and (holding ?c) (place-traj ?t ?c ?p)
                       (forall (?o - can) (not (obstructs ?t ?o)))
                       (or (= ?p pose_bin) (not (crushed ?c))))
    :effect (and (not (holding ?c)) (handempty) (when (to-clear ?c) (cleared ?c))
                 (forall (?u - traj) (not (obstructs ?u ?c)))
                 (when (= ?p pose_bin) (and (in-bin ?c) (increase (total-cost) 3)))
                 (when (= ?p pose_side) (and (ontable ?c) (increase (total-cost) 1))))))
