# Classical planners on 20 random 6-block problems, each plan against breadth-first search's optimum;
# iterated width on every single-atom goal of 5 more problems; FF's enforced hill-climbing with and without
# helpful actions.
job: search
run:
  name: search-blocksworld
  seed: 0
domain:
  blocks: 6
  problems: 20
search:
  planners: [graphplan, astar(h_max), astar(blind), gbfs(h_ff), gbfs(h_add), iterative_width(3), siw(3), lrta(h_max),
             ehc(h_ff), ehc_all(h_ff)]
  max_expansions: 500000
  max_levels: 100
lrta:
  max_trials: 1000
  max_steps: 10000
atomic:
  problems: 5
  widths: [1, 2]
