"""Classical planning: grounded STRIPS problems, GRAPHPLAN, delete-relaxation heuristics, graph search, iterated
width and LRTA*."""
