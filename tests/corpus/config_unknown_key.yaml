iterations: 50
learning_rate: 0.1
