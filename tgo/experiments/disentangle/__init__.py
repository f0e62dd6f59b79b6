"""The Panda rope-disentangling experiment (paper Sec. IV-B)."""
