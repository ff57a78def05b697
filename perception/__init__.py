"""calgraph perception: pure functions from images and point sets to measurements.

- :mod:`.mountain`: the mountain method of clustering (Yager & Filev), subtractive clustering, fuzzy c-means.
- :mod:`.flow_range`: closed-form range from image flow with known camera motion (Raviv & Albus).
- :mod:`.chessboard`: chessboard and ChArUco detection, corner-order canonicalisation, board pose by PnP.
- :mod:`.pointcloud`: voxel downsampling and known-radius sphere fits.
"""
