(define (problem commute)
  (:domain route)
  (:init (at-home))
  (:goal (at-office)))
