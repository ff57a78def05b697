job: posegraph
params: {args: ['--write', out.g2o]}
