# Lifted vs grounded planning on a tabletop: 20 random 5-block problems at each of four levels of clutter (share
# of the table under fixed obstacles), solved by four grounding strategies; every plan is executed in the geometry
# and its length compared with the symbolic optimum (breadth-first search in predicate space).
job: search
run:
  name: search-tabletop
  seed: 0
domain:
  kind: tabletop
  blocks: 5
  problems: 20
tabletop:
  length: 14.0
  width_range: [1.0, 2.0]
  tolerance: 0.2
  clutter: [0.0, 0.15, 0.3, 0.45]
  obstacles: 3
  strategies: [grid(7), sampled_bfs(10), lazy(50), greedy(50)]
  max_expansions: 20000
  max_replans: 20
  resolution: 1.0
