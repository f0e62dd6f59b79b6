# Baseline: metric KᵀK, no demonstration term, constant margin (chomp.margin).
method: chomp
