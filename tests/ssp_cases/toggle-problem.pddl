(define (problem toggle-1)
  (:domain toggle)
  (:init (p))
  (:goal (and (p) (done))))
