; The goal already holds in the initial state.
(define (problem chain-already-there)
  (:domain chain)
  (:objects l0 l1 l2 - loc)
  (:init (at l2) (next l0 l1) (next l1 l2) (next l2 l0))
  (:goal (at l2)))
