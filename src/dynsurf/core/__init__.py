"""Compile-time helpers shared by every closed-loop family (below the families, above blocks)."""
