"""rtplan: optimisation-based parking planner for a truck with 0-3 trailers."""
__version__ = "0.1.0"
