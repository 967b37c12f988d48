; Solvable: a sits on b; the goal is b on a. One plan: unstack a b, putdown a, pickup b, stack b a.
(define (problem conformance-solvable) (:domain conformance-blocks)
  (:objects a b)
  (:init (on a b) (ontable b) (clear a) (handempty))
  (:goal (on b a)))
