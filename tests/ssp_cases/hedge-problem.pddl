(define (problem hedge-1)
  (:domain hedge)
  (:init (at-start))
  (:goal (arrived)))
