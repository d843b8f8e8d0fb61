(define (problem nested-1)
  (:domain nested)
  (:init (ready))
  (:goal (b)))
