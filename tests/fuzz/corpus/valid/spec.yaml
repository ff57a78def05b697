# a small sweep of the cluster subcommand (fast), for the fuzz corpus
job: cluster
params: {dataset: blobs2d}
axes:
  method: [mountain, subtractive]
seeds: [0, 1]
