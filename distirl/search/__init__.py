"""Classical planning: grounded STRIPS problems, GRAPHPLAN, delete-relaxation heuristics, graph search, iterated
width, LRTA*, FF's enforced hill-climbing, and lifted tabletop planning with sampled action parameters."""
