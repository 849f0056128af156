families: [follow_stop, parked_ahead, curve]
seeds: [1]
