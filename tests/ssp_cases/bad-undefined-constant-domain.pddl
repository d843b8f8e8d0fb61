; Undefined constant `depot` in an effect, line 10 (only `hub` is declared).
(define (domain courier)
  (:requirements :strips :typing)
  (:types package place)
  (:constants hub - place)
  (:predicates (at ?p - package ?l - place) (bundled))
  (:action send-home
    :parameters (?p - package)
    :precondition (at ?p hub)
    :effect (and (not (at ?p hub)) (at ?p depot))))
