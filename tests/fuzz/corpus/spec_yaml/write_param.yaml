job: posegraph
params: {write: out.g2o}
