; Walk to the ledge, then one climb attempt: 0.7 reach the top, 0.3 fall.
; After a fall only `wave` applies, and it just toggles (waving): a dead end
; that still has an applicable action (a 2-state cycle).
(define (domain cliff)
  (:requirements :strips :negative-preconditions :conditional-effects :probabilistic-effects)
  (:predicates (at-start) (at-ledge) (at-top) (fallen) (waving))
  (:action walk
    :parameters ()
    :precondition (at-start)
    :effect (and (not (at-start)) (at-ledge)))
  (:action climb
    :parameters ()
    :precondition (and (at-ledge) (not (fallen)))
    :effect (probabilistic 0.7 (and (not (at-ledge)) (at-top))
                           0.3 (fallen)))
  (:action wave
    :parameters ()
    :precondition (fallen)
    :effect (and (when (waving) (not (waving)))
                 (when (not (waving)) (waving)))))
