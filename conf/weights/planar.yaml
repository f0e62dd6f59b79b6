# θ = [λ_smooth, λ_obs, λ_demo, λ_man] (eq. 10), the same for every scene and both planners
# (CHOMP ignores demo and man).
smooth: 1.0
obs: 1000.0
demo: 0.01
man: 0.0
