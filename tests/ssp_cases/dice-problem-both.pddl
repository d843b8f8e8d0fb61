(define (problem dice-both)
  (:domain dice)
  (:init (may-roll) (may-bet))
  (:goal (won)))
