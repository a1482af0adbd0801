"""Control laws: plain functions of arrays, and the thin stateful controllers that own ``ξ``."""
