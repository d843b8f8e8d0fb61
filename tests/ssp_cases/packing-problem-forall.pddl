; a: red fragile light   b: heavy (not red, so never packable)
; c: red heavy           d: plain light
(define (problem packing-forall)
  (:domain packing)
  (:objects a b c d - item)
  (:init (red a) (fragile a) (heavy b) (red c) (heavy c))
  (:goal (and (sealed)
              (forall (?x - item) (imply (not (red ?x)) (not (packed ?x))))
              (or (ready) (packed d)))))
