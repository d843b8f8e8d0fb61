; Domain constant `hub`; equality in preconditions.
(define (domain courier)
  (:requirements :strips :typing :equality :negative-preconditions)
  (:types package place)
  (:constants hub - place)
  (:predicates (at ?p - package ?l - place)
               (link ?a ?b - place)
               (airport ?l - place)
               (bundled))
  (:action ship
    :parameters (?p - package ?from ?to - place)
    :precondition (and (at ?p ?from) (link ?from ?to))
    :effect (and (not (at ?p ?from)) (at ?p ?to)))
  ; flights only go to the hub
  (:action airlift
    :parameters (?p - package ?from ?to - place)
    :precondition (and (at ?p ?from) (airport ?from) (= ?to hub))
    :effect (and (not (at ?p ?from)) (at ?p ?to)))
  ; needs two different packages at the hub
  (:action consolidate
    :parameters (?p1 ?p2 - package)
    :precondition (and (not (= ?p1 ?p2)) (at ?p1 hub) (at ?p2 hub) (not (bundled)))
    :effect (bundled)))
