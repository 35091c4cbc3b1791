"""Classical planning: grounded STRIPS problems, delete-relaxation heuristics, graph search, iterated width and
LRTA*."""
