; Undefined object `pk9` in the goal, line 9 (domain: courier-domain.pddl).
(define (problem courier-bad)
  (:domain courier)
  (:objects pk1 pk2 - package
            a b c - place)
  (:init (at pk1 a) (at pk2 b)
         (link a hub) (link b c) (link c hub))
  (:goal (and (bundled)
              (at pk1 hub) (at pk9 hub))))
