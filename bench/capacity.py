#!/usr/bin/python3
"""`make capacity` (bench/capacity.sh makes the media and calls this): how many simulated live
cameras one machine holds, flat360's daemon against one ffmpeg v360 process per camera.

Each camera is a session of one loopback RTSP server (scripts/rtsp_server.py --sessions) that
plays a pre-encoded 3840x1920 15 fps H.264 file as it is coded, over TCP; each camera has two
1920x1080 flat views (hfov 90, bilinear, azimuths 0 and 180). A trial with N cameras warms up,
then holds for HOLD seconds, and passes when for every camera, over the hold:

  - no frame was dropped (flat360: flat360_dropped_total; ffmpeg: no RTP packet reported
    missing, no decoding error logged),
  - the lag's 99th percentile is at most 1 s (flat360: its lag histogram, the number of frames
    over 1 s at most 1 % of those measured; ffmpeg: from its -progress reports every 0.5 s,
    lag = wall time - output time, against the smallest seen, at most 1 % of reports over 1 s),
  - at least 98 % of the frames the camera sent were flattened (15 x HOLD).

A trial is cut short as soon as it cannot pass any more. N is searched by doubling from 1 up to
the first failure (or MAX_N), then by halving the interval between the last N held and the first
that failed. CPU per camera-frame is the processes' user + system time (/proc/PID/stat) over
the hold divided by the frames decoded in it (flat360: flat360_frames_in_total, which counts a
dropped frame too; ffmpeg: its frame count).

Usage: capacity.py BIN CLIP WORKDIR
Environment: HOLD_SECONDS, WARMUP_SECONDS, MAX_N, ONLY=flat360|ffmpeg, KEEP_GOING=1 (a failing
trial is not cut short, so its CPU figures cover the whole hold).
"""
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request

FPS = 15
LAG_LIMIT_S = 1.0
SHARE_OVER = 0.01
MIN_SHARE_FRAMES = 0.98
V360 = "v360=input=e:output=flat:h_fov=90:v_fov=58.7155:w=1920:h=1080:interp=linear"
TICK = os.sysconf("SC_CLK_TCK")
# KEEP_GOING=1: a failing trial runs its whole hold (its CPU figures then cover all of it).
KEEP_GOING = os.environ.get("KEEP_GOING", "") not in ("", "0")


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def cpu_seconds(pid):
    """User + system CPU seconds of a process (all its threads), or None when it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / TICK
    except (OSError, IndexError, ValueError):
        return None


def stop(proc, wait=10):
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(wait)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


class Server:
    def __init__(self, root, clip):
        self.port = free_port()
        self.proc = subprocess.Popen(
            ["/usr/bin/python3", os.path.join(root, "scripts/rtsp_server.py"), clip, str(self.port), "--sessions"],
            stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True)
        line = self.proc.stdout.readline().strip()
        if line != "ready":
            sys.exit(f"capacity: the RTSP server did not start ({line!r}); make deps installs GStreamer")
        self.url = f"rtsp://127.0.0.1:{self.port}/clip"


class Verdict:
    def __init__(self, n):
        self.n, self.ok, self.why = n, True, ""
        self.frames = self.cpu = 0.0
        self.p99 = 0.0  # worst camera's p99 lag (s)
        self.dropped = 0
        self.seconds = 0.0

    def fail(self, why):
        if self.ok:
            self.ok, self.why = False, why


def scrape(port):
    """flat360's metrics: {(metric, camera, le): value}."""
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=5) as r:
        text = r.read().decode()
    out = {}
    for line in text.splitlines():
        m = re.match(r'^(\w+)\{camera="([^"]*)"(?:,le="([^"]*)")?\} (\S+)$', line)
        if m:
            out[(m.group(1), m.group(2), m.group(3))] = float(m.group(4))
    return out


def flat360_trial(bin_, url, work, n, hold, warm):
    v = Verdict(n)
    trial = os.path.join(work, f"flat360_{n}")
    subprocess.run(["rm", "-rf", trial], check=True)
    os.makedirs(trial)
    mport = free_port()
    cfg = os.path.join(trial, "capacity.toml")
    with open(cfg, "w") as f:
        f.write(f'[daemon]\nledger = "{trial}/ledger.jsonl"\noutput_dir = "{trial}/out"\n'
                f'cache_dir = "{work}/cache"\nmetrics = "127.0.0.1:{mport}"\n')
        for k in range(1, n + 1):
            f.write(f'\n[[camera]]\nname = "cam{k}"\nsource = {{ url = "{url}", timeout_seconds = 10 }}\n')
            for name, az in (("front", 0.0), ("back", 180.0)):
                f.write(f'[[camera.view]]\nname = "{name}"\nazimuth = {az}\nhfov = 90.0\nsize = [1920, 1080]\n'
                        f'interp = "bilinear"\n')
    log = open(os.path.join(trial, "daemon.log"), "w")
    proc = subprocess.Popen([bin_, "run", "--config", cfg, "--discard"], stdout=log, stderr=log,
                            stdin=subprocess.DEVNULL)
    cams = [f"cam{k}" for k in range(1, n + 1)]
    try:
        deadline = time.time() + warm + 20
        time.sleep(warm)
        while True:
            try:
                m = scrape(mport)
                if all(m.get(("flat360_frames_in_total", c, None), 0) > 0 for c in cams):
                    break
            except OSError:
                pass
            if proc.poll() is not None or time.time() > deadline:
                v.fail("cameras did not all start")
                return v
            time.sleep(0.5)
        m0, c0, s0, t0 = scrape(mport), cpu_seconds(proc.pid), None, time.time()
        expected = FPS * hold
        allowance = int(SHARE_OVER * expected)

        def tally(m):
            worst_over, frames, dropped, errors = 0, 0, 0, 0
            for c in cams:
                d = lambda k, le=None: m.get((k, c, le), 0) - m0.get((k, c, le), 0)  # noqa: E731
                count = d("flat360_lag_seconds_count")
                over = count - d("flat360_lag_seconds_bucket", "1")
                worst_over = max(worst_over, over)
                # Decoded frames (a dropped frame was decoded and hashed too: its CPU counts).
                frames += d("flat360_frames_in_total")
                dropped += d("flat360_dropped_total")
                errors += d("flat360_errors_total")
            return worst_over, frames, dropped, errors

        m = m0
        while time.time() - t0 < hold:
            time.sleep(1)
            if proc.poll() is not None:
                v.fail("the daemon exited")
                return v
            m = scrape(mport)
            over, _, dropped, errors = tally(m)
            if dropped:
                v.fail(f"{int(dropped)} frames dropped")
            elif errors:
                v.fail(f"{int(errors)} stream gaps (reconnections)")
            elif over > allowance:
                v.fail(f"lag over {LAG_LIMIT_S:g} s for {int(over)} frames of one camera (> 1 %)")
            if not v.ok and not KEEP_GOING:
                break
        v.seconds = time.time() - t0
        c1 = cpu_seconds(proc.pid)
        over, frames, dropped, _ = tally(m)
        v.frames, v.dropped = frames, int(dropped)
        v.cpu = (c1 - c0) if c1 is not None and c0 is not None else 0.0
        v.p99 = max(m.get(("flat360_lag_p99_ms", c, None), 0) for c in cams) / 1000.0
        if v.ok:
            for c in cams:
                got = m.get(("flat360_lag_seconds_count", c, None), 0) - m0.get(("flat360_lag_seconds_count", c, None), 0)
                if got < MIN_SHARE_FRAMES * expected * v.seconds / hold:
                    v.fail(f"{c}: {int(got)} frames flattened of {int(expected * v.seconds / hold)} sent")
                    break
        return v
    finally:
        stop(proc)
        log.close()


class FfmpegCamera:
    """One ffmpeg process: decodes the stream, splits it into two v360 views, discards them."""

    def __init__(self, url, log_path):
        graph = f"[0:v]split=2[a][b];[a]{V360}:yaw=0[f];[b]{V360}:yaw=180[r]"
        self.log = open(log_path, "w")
        self.proc = subprocess.Popen(
            ["ffmpeg", "-nostdin", "-hide_banner", "-nostats", "-v", "warning", "-rtsp_transport", "tcp", "-i", url,
             "-filter_complex", graph, "-map", "[f]", "-f", "null", "-", "-map", "[r]", "-f", "null", "-",
             "-progress", "pipe:1", "-stats_period", "0.5"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True)
        self.reports = []  # (wall time, frame, output time s)
        self.problems = []  # (wall time, line)
        self.lock = threading.Lock()
        threading.Thread(target=self._progress, daemon=True).start()
        threading.Thread(target=self._stderr, daemon=True).start()

    def _progress(self):
        frame, out_us = 0, 0
        for line in self.proc.stdout:
            k, _, val = line.strip().partition("=")
            if k == "frame":
                frame = int(val or 0)
            elif k == "out_time_us" and val.lstrip("-").isdigit():
                out_us = int(val)
            elif k == "progress":
                with self.lock:
                    self.reports.append((time.time(), frame, out_us / 1e6))

    def _stderr(self):
        for line in self.proc.stderr:
            self.log.write(line)
            low = line.lower()
            if "missed" in low or "error" in low or "corrupt" in low or "invalid" in low or "concealing" in low:
                with self.lock:
                    self.problems.append((time.time(), line.strip()))

    def window(self, t0):
        """Frames, lag samples (s) and problems since t0."""
        with self.lock:
            reps = list(self.reports)
            probs = [p for p in self.problems if p[0] >= t0]
        if not reps:
            return 0, [], probs
        base = min(w - o for w, _, o in reps if o > 0) if any(o > 0 for _, _, o in reps) else 0
        inside = [r for r in reps if r[0] >= t0]
        before = [r for r in reps if r[0] < t0]
        start_frame = before[-1][1] if before else 0
        frames = (inside[-1][1] - start_frame) if inside else 0
        lags = [(w - o) - base for w, _, o in inside]
        return frames, lags, probs


def ffmpeg_trial(url, work, n, hold, warm):
    v = Verdict(n)
    trial = os.path.join(work, f"ffmpeg_{n}")
    subprocess.run(["rm", "-rf", trial], check=True)
    os.makedirs(trial)
    cams = [FfmpegCamera(url, os.path.join(trial, f"cam{k}.log")) for k in range(1, n + 1)]
    try:
        deadline = time.time() + warm + 20
        time.sleep(warm)
        while not all(c.reports and c.reports[-1][1] > 0 for c in cams):
            if any(c.proc.poll() is not None for c in cams) or time.time() > deadline:
                v.fail("cameras did not all start")
                return v
            time.sleep(0.5)
        t0 = time.time()
        c0 = [cpu_seconds(c.proc.pid) for c in cams]
        expected = FPS * hold
        allowance = int(SHARE_OVER * hold / 0.5)
        while time.time() - t0 < hold:
            time.sleep(1)
            if any(c.proc.poll() is not None for c in cams):
                v.fail("an ffmpeg process exited")
                break
            for c in cams:
                _, lags, probs = c.window(t0)
                if probs:
                    v.fail(f"ffmpeg reported: {probs[0][1][:70]}")
                elif sum(1 for x in lags if x > LAG_LIMIT_S) > allowance:
                    v.fail(f"lag over {LAG_LIMIT_S:g} s in more than 1 % of one process's reports")
            if not v.ok and not KEEP_GOING:
                break
        v.seconds = time.time() - t0
        c1 = [cpu_seconds(c.proc.pid) for c in cams]
        v.cpu = sum(b - a for a, b in zip(c0, c1) if a is not None and b is not None)
        for c in cams:
            frames, lags, probs = c.window(t0)
            v.frames += frames
            v.dropped += len(probs)
            if lags:
                lags.sort()
                v.p99 = max(v.p99, lags[max(1, -(-len(lags) * 99 // 100)) - 1])
            if v.ok and frames < MIN_SHARE_FRAMES * expected * v.seconds / hold:
                v.fail(f"{int(frames)} frames flattened of {int(expected * v.seconds / hold)} sent")
        return v
    finally:
        for c in cams:
            stop(c.proc)
            c.log.close()


def search(name, trial, max_n, log):
    """The largest N that holds: doubling, then bisection. Returns (N, verdicts)."""
    verdicts = {}

    def run(n):
        t = time.time()
        v = trial(n)
        verdicts[n] = v
        per = v.cpu / v.frames * 1000 if v.frames else float("nan")
        state = "held" if v.ok else f"FAILED: {v.why}"
        log(f"  {name:8} N={n:<3} {state}; {v.seconds:4.0f} s, {int(v.frames)} frames, lag p99 {v.p99:.2f} s, "
            f"CPU {per:.1f} ms per camera-frame ({time.time() - t:.0f} s)")
        return v.ok

    good, bad, n = 0, None, 1
    while n <= max_n:
        if run(n):
            good = n
            n *= 2
        else:
            bad = n
            break
    if bad is None and good < max_n:
        if run(max_n):
            good = max_n
        else:
            bad = max_n
    while bad is not None and bad - good > 1:
        mid = (good + bad) // 2
        if run(mid):
            good = mid
        else:
            bad = mid
    return good, verdicts


def main():
    bin_, clip, work = sys.argv[1:4]
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    hold = float(os.environ.get("HOLD_SECONDS", "60"))
    warm = float(os.environ.get("WARMUP_SECONDS", "10"))
    max_n = int(os.environ.get("MAX_N", "16"))
    only = os.environ.get("ONLY", "")
    log = lambda s: print(s, flush=True)  # noqa: E731
    server = Server(root, clip)
    started = time.time()
    try:
        log(f"capacity: {clip}, hold {hold:g} s after {warm:g} s of warm-up, N up to {max_n}")
        results = {}
        if only in ("", "flat360"):
            results["flat360"] = search("flat360", lambda n: flat360_trial(bin_, server.url, work, n, hold, warm),
                                        max_n, log)
        if only in ("", "ffmpeg"):
            results["ffmpeg"] = search("ffmpeg", lambda n: ffmpeg_trial(server.url, work, n, hold, warm), max_n, log)
    finally:
        stop(server.proc)
    with open("/proc/cpuinfo") as f:
        model = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), "?")
    load = open("/proc/loadavg").read().split()[:3]
    print()
    print(f"CPU: {model}, {os.cpu_count()} cores; load average before the last trial ended: {' '.join(load)}")
    print(f"live capacity: 3840x1920 15 fps H.264 over RTSP/TCP, two 1920x1080 views per camera, "
          f"held {hold:g} s with no drop and lag p99 <= 1 s ({time.time() - started:.0f} s in all)")
    print(f"{'':26} {'cameras':>8} {'lag p99 s':>10} {'CPU ms per':>11} {'CPU cores':>10}")
    print(f"{'':26} {'held':>8} {'(at N)':>10} {'camera-frame':>11} {'(at N)':>10}")
    row = {}
    for name, label in (("flat360", "flat360 run (one daemon)"), ("ffmpeg", "ffmpeg v360 (one per cam)")):
        if name not in results:
            continue
        n, verdicts = results[name]
        v = verdicts.get(n) or verdicts.get(1)
        per = v.cpu / v.frames * 1000 if v and v.frames else float("nan")
        cores = v.cpu / v.seconds if v and v.seconds else float("nan")
        row[name] = (n, per)
        print(f"{label:26} {n:>8} {v.p99 if v else float('nan'):>10.2f} {per:>11.1f} {cores:>10.2f}")
    if len(row) == 2:
        (nf, pf), (ng, pg) = row["flat360"], row["ffmpeg"]
        ratio = f"{nf / ng:.2f}" if ng else ("inf" if nf else "n/a")
        print(f"{'ratio flat360 / ffmpeg':26} {ratio:>8} {'':>10} {pg / pf if pf else float('nan'):>11.2f}"
              f"   (cameras: target >= 2; CPU: ffmpeg's per flat360's)")


if __name__ == "__main__":
    main()
