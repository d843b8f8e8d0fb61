; Type hierarchy: pickup < truck < vehicle, car < vehicle.
; drive (any vehicle, along roads); express (trucks only, along rails).
(define (domain fleet)
  (:requirements :strips :typing)
  (:types pickup - truck
          car truck - vehicle
          vehicle place - object)
  (:predicates (at ?v - vehicle ?p - place)
               (road ?a ?b - place)
               (rail ?a ?b - place))
  (:action drive
    :parameters (?v - vehicle ?from ?to - place)
    :precondition (and (at ?v ?from) (road ?from ?to))
    :effect (and (not (at ?v ?from)) (at ?v ?to)))
  (:action express
    :parameters (?t - truck ?from ?to - place)
    :precondition (and (at ?t ?from) (rail ?from ?to))
    :effect (and (not (at ?t ?from)) (at ?t ?to))))
