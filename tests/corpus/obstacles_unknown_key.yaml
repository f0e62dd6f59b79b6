walls:
  - {center: [0.9, 0.6], size: [0.1, 0.1]}
