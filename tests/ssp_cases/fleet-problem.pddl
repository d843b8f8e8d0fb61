(define (problem fleet-1)
  (:domain fleet)
  (:objects c1 - car
            p1 - pickup
            s m g - place)
  (:init (at c1 s) (at p1 s)
         (road s m) (road m g)
         (rail s g))
  (:goal (and (at c1 g) (at p1 g))))
