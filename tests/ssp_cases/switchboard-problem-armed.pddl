(define (problem board-armed)
  (:domain switchboard)
  (:init (panel) (armed))
  (:goal (and (done) (clean) (not (broken)))))
