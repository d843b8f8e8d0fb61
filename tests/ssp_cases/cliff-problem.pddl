(define (problem cliff-1)
  (:domain cliff)
  (:init (at-start))
  (:goal (at-top)))
