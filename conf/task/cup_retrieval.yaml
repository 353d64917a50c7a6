name: cup_retrieval
num_stages: 5
drawer_open_distance: 0.12
