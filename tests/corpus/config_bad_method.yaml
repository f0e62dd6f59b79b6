method: rrt
