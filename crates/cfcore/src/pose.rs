//! Planar square-marker pose: IPPE (both solutions) and H = K^-1 H~ decomposition.
