description: One short scenario per family; used by the tests and the README.
families: all
seeds: [9000]
