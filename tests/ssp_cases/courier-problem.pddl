(define (problem courier-1)
  (:domain courier)
  (:objects pk1 pk2 - package
            a b c - place)
  (:init (at pk1 a) (at pk2 b)
         (link a hub) (link b c) (link c hub)
         (airport b))
  (:goal (and (bundled) (at pk1 hub))))
