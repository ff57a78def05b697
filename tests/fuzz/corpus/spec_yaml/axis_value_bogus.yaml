job: cluster
axes:
  method: [mountain, bogus]
