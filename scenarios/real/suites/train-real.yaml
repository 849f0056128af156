description: Real road networks for data generation and training, fifty seeds of every real-network family (seeds 0-49).
families: all
seeds: {start: 0, count: 50}
