#!/usr/bin/python3
"""The peer of matscan's HAC benchmark: scipy.cluster.hierarchy.linkage.

usage: scipy_hac.py VECTORS N D LINKAGE DISTANCE T_D
VECTORS holds N x D float64 values (row-major, native byte order). Prints
"seconds S" (CPU time of pdist + linkage + fcluster, excluding the file read) and then
the flat cluster of every vector at distance threshold T_D, on one line.
DISTANCE: ssd (squared Euclidean / (D / 3), matscan's SSD/n) or cosine.
"""
import sys
import time

try:
    import numpy as np
    from scipy.cluster.hierarchy import fcluster, linkage
    from scipy.spatial.distance import pdist
except ImportError as e:  # the benchmark reports the peer as missing
    print("missing", e)
    sys.exit(3)

path, n, d, method, distance, t_d = sys.argv[1:7]
n, d, t_d = int(n), int(d), float(t_d)
x = np.fromfile(path, dtype=np.float64).reshape(n, d)
start = time.process_time()
if distance == "ssd":
    dist = pdist(x, "sqeuclidean") / (d / 3)
else:
    dist = pdist(x, "cosine")
z = linkage(dist, method)
labels = fcluster(z, t_d, criterion="distance")
seconds = time.process_time() - start
print("seconds", seconds)
print(" ".join(map(str, labels)))
