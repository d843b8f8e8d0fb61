(define (problem wiring-charged)
  (:domain wiring)
  (:init (present) (charged))
  (:goal (lit)))
