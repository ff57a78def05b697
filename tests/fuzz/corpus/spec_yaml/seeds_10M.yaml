job: cluster
seeds: {start: 0, count: 10000000}
