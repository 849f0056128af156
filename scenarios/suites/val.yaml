description: Closed-loop validation, ten seeds of every family (seeds 2000-2009; never trained on, and not the test suite), to choose checkpoints and options on before reporting `test`.
families: all
seeds: {start: 2000, count: 10}
