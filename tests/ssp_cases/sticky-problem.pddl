; (packed d) holds initially and can never be deleted, so the goal is unreachable.
(define (problem sticky-1)
  (:domain sticky)
  (:objects a b c d - item)
  (:init (packed d))
  (:goal (not (packed d))))
