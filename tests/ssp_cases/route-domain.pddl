; From home: a one-step shortcut (0.9 office, 0.1 ditch = dead end) or a
; safe three-step detour home -> a -> b -> office.
(define (domain route)
  (:requirements :strips :probabilistic-effects)
  (:predicates (at-home) (at-a) (at-b) (at-office) (in-ditch))
  (:action shortcut
    :parameters ()
    :precondition (at-home)
    :effect (and (not (at-home))
                 (probabilistic 0.9 (at-office) 0.1 (in-ditch))))
  (:action detour-1
    :parameters ()
    :precondition (at-home)
    :effect (and (not (at-home)) (at-a)))
  (:action detour-2
    :parameters ()
    :precondition (at-a)
    :effect (and (not (at-a)) (at-b)))
  (:action detour-3
    :parameters ()
    :precondition (at-b)
    :effect (and (not (at-b)) (at-office))))
