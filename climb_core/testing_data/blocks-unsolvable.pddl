; Unsolvable: two blocks cannot each be on the other. A planner must not answer SOLVED.
(define (problem conformance-unsolvable) (:domain conformance-blocks)
  (:objects a b)
  (:init (ontable a) (ontable b) (clear a) (clear b) (handempty))
  (:goal (and (on a b) (on b a))))
