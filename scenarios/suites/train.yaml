description: Data generation and training, fifty seeds of every family (seeds 0-49).
families: all
seeds: {start: 0, count: 50}
