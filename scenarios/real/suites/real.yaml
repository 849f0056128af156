description: Real road networks (OpenStreetMap, OpenDRIVE and SUMO's own city networks), twenty test seeds of every real-network family (seeds 1000-1019; never used for training).
families: all
seeds: {start: 1000, count: 20}
