# The paper's method: metric KᵀWK, demonstration term, variance-scaled margins.
method: tgo
