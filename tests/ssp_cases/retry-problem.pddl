(define (problem retry-1)
  (:domain retry)
  (:init (coin))
  (:goal (done)))
