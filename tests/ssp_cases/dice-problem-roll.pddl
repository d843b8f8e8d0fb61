(define (problem dice-roll-only)
  (:domain dice)
  (:init (may-roll))
  (:goal (won)))
