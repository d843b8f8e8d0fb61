(define (problem wiring-uncharged)
  (:domain wiring)
  (:init (present))
  (:goal (lit)))
