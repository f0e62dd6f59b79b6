iterations: many
