; Well-formed problem used with bad-undefined-constant-domain.pddl.
(define (problem courier-lite)
  (:domain courier)
  (:objects pk1 - package)
  (:init (at pk1 hub))
  (:goal (bundled)))
