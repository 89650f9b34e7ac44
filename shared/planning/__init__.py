"""The planning block: probabilistic road map, G2 clothoid splines, synthetic paths, arc-length sampling."""
