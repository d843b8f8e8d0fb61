; Shortest route l0 -> l1 -> l2 -> l3 -> l4 takes 4 moves; the detour
; l0 -> d1 -> d2 -> d3 -> d4 -> l4 takes 5; two backward edges are distractors.
(define (problem chain-4)
  (:domain chain)
  (:objects l0 l1 l2 l3 l4 d1 d2 d3 d4 - loc)
  (:init (at l0)
         (next l0 l1) (next l1 l2) (next l2 l3) (next l3 l4)
         (next l1 l0) (next l2 l1)
         (next l0 d1) (next d1 d2) (next d2 d3) (next d3 d4) (next d4 l4))
  (:goal (at l4)))
