#!/usr/bin/python3
"""Draws matscan_scale_benchmark's table: tasks in the database (log x)
against the coordinator's dispatch latency (median, p95) and its memory
(VmRSS, VmHWM) with the database's size.

usage: scale_plot.py TABLE.csv OUT.png
"""
import csv
import sys

try:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
except ImportError as e:  # the benchmark says the plot is missing
    print("missing", e)
    sys.exit(3)

rows = list(csv.DictReader(open(sys.argv[1])))
tasks = [int(r["tasks"]) for r in rows]
col = lambda name: [float(r[name]) for r in rows]

fig, (lat, mem) = plt.subplots(1, 2, figsize=(11, 4.2), dpi=110)
lat.plot(tasks, col("latency_median_ms"), "o-", label="median")
lat.plot(tasks, col("latency_p95_ms"), "s--", label="p95")
lat.set_xscale("log")
lat.set_ylim(bottom=0)
lat.set_xlabel("tasks in the database")
lat.set_ylabel("dispatch latency (ms): submit -> ASSIGN")
lat.set_title("dispatch of fresh work")
lat.grid(True, which="both", alpha=0.3)
lat.legend()

mem.plot(tasks, col("rss_mb"), "o-", label="coordinator VmRSS")
mem.plot(tasks, col("hwm_mb"), "s--", label="coordinator VmHWM (peak)")
mem.plot(tasks, col("db_mb"), "^:", label="database file (+ WAL)")
mem.set_xscale("log")
mem.set_yscale("log")
mem.set_xlabel("tasks in the database")
mem.set_ylabel("MB")
mem.set_title("memory and database size")
mem.grid(True, which="both", alpha=0.3)
mem.legend()

fig.suptitle("matscan-coordinator at 10^2..10^%d objects, 100 tasks an object" % (len(str(int(rows[-1]["objects"]))) - 1))
fig.tight_layout()
fig.savefig(sys.argv[2])
