(define (problem board-unarmed)
  (:domain switchboard)
  (:init (panel))
  (:goal (and (done) (clean) (not (broken)))))
