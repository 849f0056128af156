description: The evaluation suite, ten seeds of every family (seeds 1000-1009; never used for training).
families: all
seeds: {start: 1000, count: 10}
