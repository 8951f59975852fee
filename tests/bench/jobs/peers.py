#!/usr/bin/python3
"""The job systems a user would pick instead of matscan's, on no-op tasks,
2 worker processes, from Debian's packages: Celery 5 with a Redis broker and
result backend (task_acks_late) and Dask distributed (LocalCluster).
Prints one line per peer: `<name> <tasks> tasks in <s> s = <rate> tasks/s`.
Redis runs on a free loopback port with no persistence and is stopped by its
pid. usage: peers.py [--tasks N]"""
import os, socket, subprocess, sys, tempfile, time  # noqa: E401

N = int(sys.argv[sys.argv.index('--tasks') + 1]) if '--tasks' in sys.argv else 5000


def free_port():
    s = socket.socket()
    s.bind(('127.0.0.1', 0))
    port = s.getsockname()[1]
    s.close()
    return port


def celery_run(tmp):
    port = free_port()
    redis = subprocess.Popen(['redis-server', '--port', str(port), '--bind', '127.0.0.1', '--save', '',
                              '--appendonly', 'no'], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    worker = None
    try:
        with open(os.path.join(tmp, 'noop_app.py'), 'w') as f:
            f.write(f'''from celery import Celery
app = Celery('noop_app', broker='redis://127.0.0.1:{port}/0', backend='redis://127.0.0.1:{port}/1')
app.conf.task_acks_late = True
app.conf.worker_prefetch_multiplier = 4
@app.task(name='noop')
def noop(i):
    return i
''')
        sys.path.insert(0, tmp)
        env = dict(os.environ, PYTHONPATH=tmp)
        import noop_app
        deadline = time.time() + 30
        while True:  # redis up?
            try:
                socket.create_connection(('127.0.0.1', port), 0.5).close()
                break
            except OSError:
                if time.time() > deadline or redis.poll() is not None:
                    raise RuntimeError(f'redis-server did not start on port {port}')
                time.sleep(0.05)
        worker = subprocess.Popen([sys.executable, '-m', 'celery', '-A', 'noop_app', 'worker', '--concurrency', '2',
                                   '--pool', 'prefork', '--loglevel', 'WARNING', '--without-gossip',
                                   '--without-mingle', '--without-heartbeat'],
                                  cwd=tmp, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        noop_app.noop.delay(0).get(timeout=60)  # the workers are up
        t0 = time.time()
        results = [noop_app.noop.delay(i) for i in range(N)]
        for r in results:
            r.get(timeout=600)
        elapsed = time.time() - t0
        del results, r
        return elapsed
    finally:
        import gc
        gc.collect()
        if worker:
            worker.terminate()
            try:
                worker.wait(10)
            except subprocess.TimeoutExpired:
                worker.kill()
        redis.terminate()
        redis.wait()


def dask_run():
    from dask.distributed import Client, LocalCluster

    def noop(i):
        return i

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        client.submit(noop, -1).result()
        t0 = time.time()
        futures = client.map(noop, range(N), pure=False)
        client.gather(futures)
        return time.time() - t0


if __name__ == '__main__':
    with tempfile.TemporaryDirectory() as tmp:
        try:
            s = celery_run(tmp)
            print(f'celery+redis {N} tasks in {s:.2f} s = {N / s:.0f} tasks/s', flush=True)
        except Exception as e:  # noqa: BLE001 - a missing peer is reported, not fatal
            print(f'celery+redis unavailable: {e}', flush=True)
    try:
        s = dask_run()
        print(f'dask {N} tasks in {s:.2f} s = {N / s:.0f} tasks/s', flush=True)
    except Exception as e:  # noqa: BLE001
        print(f'dask unavailable: {e}', flush=True)
