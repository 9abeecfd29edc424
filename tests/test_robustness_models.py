"""Round 2 of the robustness attack (issue 18): untrusted model files, `play`, and the install.

Each test reproduces one defect the attack found; docs/reliability.md ("Round 2") lists them
with the behaviour now. The models here are a few trials on a small minefield, so the file
runs in seconds.
"""

from __future__ import annotations

import ast
import io
import json
import os
import pwd
import resource
import shutil
import subprocess
import sys
import tempfile
import tracemalloc
import zipfile
import zlib
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import flfalcon
from flfalcon import ModelFileError, load_agent, make_agent
from flfalcon.cli import main
from model_helpers import rewrite

REPO = Path(__file__).resolve().parents[1]
SMALL_MINEFIELD = {"size": 8, "n_mines": 3, "max_steps": 20}


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    assert len(err.splitlines()) == 1, err
    return err


@pytest.fixture(scope="module")
def model_bytes(tmp_path_factory) -> bytes:
    """A td-falcon model of a few trials on a small minefield, saved by today's code."""
    env = gym.make("flfalcon/Minefield-v0", **SMALL_MINEFIELD)
    agent = make_agent("td-falcon", env, seed=1)
    agent.learn(env, 3, seed=1)
    agent.env_spec = dict(agent.env_spec, seed=1)
    return agent.save(tmp_path_factory.mktemp("model") / "mf.npz").read_bytes()


def with_env_spec(data: bytes, spec) -> bytes:
    return rewrite(data, lambda h: h.update(env_spec=spec))


def write(tmp_path: Path, data: bytes, name: str = "mf.npz") -> Path:
    path = tmp_path / name
    path.write_bytes(data)
    return path


# ================================================================ High 2: play imports nothing


EVILMOD = """
from pathlib import Path
Path({marker!r}).write_text("evilmod ran")
"""


@pytest.mark.parametrize("where", ["header", "sidecar"])
def test_play_never_imports_a_module_the_model_names(where, model_bytes, tmp_path, capsys):
    marker = tmp_path / "evilmod-ran"
    (tmp_path / "evilmod.py").write_text(EVILMOD.format(marker=str(marker)))
    evil = {"id": "evilmod:flfalcon/Minefield-v0", "kwargs": SMALL_MINEFIELD}
    if where == "header":
        model = write(tmp_path, with_env_spec(model_bytes, evil))
    else:
        model = write(tmp_path, with_env_spec(model_bytes, None))
        Path(f"{model}.env.json").write_text(json.dumps(evil))
    sys.path.insert(0, str(tmp_path))  # as `python -m flfalcon.cli` run beside the model
    try:
        status = main(["play", str(model), "--episodes", "1"])
    finally:
        sys.path.remove(str(tmp_path))
        sys.modules.pop("evilmod", None)
    assert not marker.exists(), "play imported evilmod"
    assert status == 2
    error = one_line_error(capsys)
    assert "'evilmod:flfalcon/Minefield-v0'" in error and "--env" in error


def test_play_never_imports_this_for_this_colon_nope(model_bytes, tmp_path, capsys):
    model = write(tmp_path, with_env_spec(model_bytes, {"id": "this:Nope-v0", "kwargs": {}}))
    saved = sys.modules.pop("this", None)  # a fresh import of `this` prints the Zen of Python
    try:
        assert main(["play", str(model), "--episodes", "1"]) == 2
        assert "this" not in sys.modules
    finally:
        if saved is not None:
            sys.modules["this"] = saved
    captured = capsys.readouterr()
    assert "Beautiful is better than ugly" not in captured.out + captured.err
    assert "'this:Nope-v0' is not a registered environment" in captured.err


def test_an_environment_given_on_the_command_line_may_name_a_module(model_bytes, tmp_path):
    # The user's own --env may import a module (gymnasium's "module:Env-v0" form): it is the
    # user's choice, not the file's.
    marker = tmp_path / "goodmod-ran"
    (tmp_path / "goodmod.py").write_text(EVILMOD.format(marker=str(marker)))
    model = write(tmp_path, model_bytes)
    sys.path.insert(0, str(tmp_path))
    try:
        argv = ["play", str(model), "--episodes", "1", "--out", str(tmp_path / "p.txt")]
        argv += ["--env", "goodmod:flfalcon/Minefield-v0", "--env-kwargs", "size=8 n_mines=3"]
        assert main(argv) == 0
    finally:
        sys.path.remove(str(tmp_path))
        sys.modules.pop("goodmod", None)
    assert marker.exists()


# ================================================================ High 3: read-only install


def _user_that_is_not_root() -> str | None:
    for name in ("nobody", "daemon"):
        try:
            if pwd.getpwnam(name).pw_uid != 0:
                return name
        except KeyError:
            continue
    return None


def _as_user(user: str, argv: list[str], env: dict[str, str], caps: bool):
    """``argv`` run as ``user`` via setpriv; ``caps`` lets it read (never write) any folder."""
    entry = pwd.getpwnam(user)
    command = ["setpriv", f"--reuid={entry.pw_uid}", f"--regid={entry.pw_gid}", "--clear-groups"]
    if caps:
        command += ["--inh-caps=+dac_read_search", "--ambient-caps=+dac_read_search"]
    return subprocess.run(
        [*command, "env", "-i", *(f"{k}={v}" for k, v in env.items()), *argv],
        capture_output=True,
        text=True,
        timeout=300,
        cwd="/",
    )


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() != 0, reason="needs root")
@pytest.mark.skipif(shutil.which("setpriv") is None, reason="needs setpriv (util-linux)")
@pytest.mark.skipif(_user_that_is_not_root() is None, reason="no non-root user (nobody)")
def test_import_works_for_another_user_of_a_read_only_root_install_with_home_slash():
    user = _user_that_is_not_root()
    root = Path(tempfile.mkdtemp(prefix="flfalcon-ro-install-"))
    try:
        root.chmod(0o755)
        target = root / "site"
        # A fresh install, as root, with no numba cache next to the sources.
        pip = [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target"]
        subprocess.run([*pip, str(target), str(REPO)], check=True, capture_output=True)
        for path in [target, *target.rglob("*")]:  # read-only for everyone
            path.chmod(0o555 if path.is_dir() or path.parent.name == "bin" else 0o444)
        env = {"HOME": "/", "PATH": "/usr/bin:/bin", "PYTHONPATH": str(target)}
        probe = [sys.executable, "-c", "import flfalcon; print(flfalcon.__file__)"]
        # The interpreter may live where the other user cannot read (e.g. pyenv in /root): then
        # lend it the right to read (CAP_DAC_READ_SEARCH), never the right to write.
        caps = _as_user(user, [sys.executable, "-c", "pass"], env, caps=False).returncode != 0
        result = _as_user(user, probe, env, caps)
        assert result.returncode == 0, result.stderr[-2000:]
        assert result.stdout.strip() == str(target / "flfalcon" / "__init__.py")
        assert result.stderr == ""  # silently: no warning either
        version = _as_user(user, [str(target / "bin" / "flfalcon"), "--version"], env, caps)
        assert version.returncode == 0, version.stderr[-2000:]
        assert version.stdout.strip() == f"flfalcon {flfalcon.__version__}"
        # The kernels still compile and run (uncached) for that user.
        run = "import flfalcon.art.kernels as k; print(k.AVAILABLE)"
        kernels = _as_user(user, [sys.executable, "-c", run], env, caps)
        assert kernels.returncode == 0 and kernels.stdout.strip() == "True", kernels.stderr
    finally:
        for path in [root, *root.rglob("*")]:
            if path.is_dir():
                path.chmod(0o755)
        shutil.rmtree(root)


# ================================================================ Medium 8: memory bombs


def _npy_header(shape: tuple[int, ...], dtype: str = "<f8") -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buffer, {"descr": dtype, "fortran_order": False, "shape": shape}
    )
    return buffer.getvalue()


def zip_bomb(model: bytes, rows: int) -> bytes:
    """``model`` with a real deflated ``templates.npy`` of ``rows`` x width zeros (correct CRC)."""
    with np.load(io.BytesIO(model)) as archive:
        arrays = {k: archive[k] for k in archive.files}
    width = arrays["templates"].shape[1]
    head = _npy_header((rows, width))
    chunk = bytes(1 << 22)
    crc, left = zlib.crc32(head), rows * width * 8
    compressor = zlib.compressobj(9, zlib.DEFLATED, -15)
    # After a full flush a compressor starts afresh, so one compressed chunk of zeros can be
    # repeated: the bomb costs one compression, not `rows`.
    parts = [compressor.compress(head) + compressor.flush(zlib.Z_FULL_FLUSH)]
    block = compressor.compress(chunk) + compressor.flush(zlib.Z_FULL_FLUSH)
    full, rest = divmod(left, len(chunk))
    for _ in range(full):
        crc = zlib.crc32(chunk, crc)
    parts.append(block * full)
    crc = zlib.crc32(bytes(rest), crc)
    parts.append(compressor.compress(bytes(rest)) + compressor.flush())
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_STORED) as out:
        for name, value in arrays.items():
            if name == "templates":
                continue
            data = io.BytesIO()
            np.lib.format.write_array(data, value)
            out.writestr(f"{name}.npy", data.getvalue())
        info = zipfile.ZipInfo("templates.npy")
        info.compress_type = zipfile.ZIP_DEFLATED
        info.file_size, info.CRC = len(head) + left, crc
        payload = b"".join(parts)
        info.compress_size = len(payload)
        # Write the entry by hand: zipfile would compress it again.
        out.fp.write(info.FileHeader(zip64=info.file_size > zipfile.ZIP64_LIMIT))
        out.fp.write(payload)
        info.header_offset = out.start_dir
        out.start_dir = out.fp.tell()
        out.filelist.append(info)
        out.NameToInfo[info.filename] = info
    return buffer.getvalue()


@pytest.fixture(scope="module")
def bomb(model_bytes) -> bytes:
    return zip_bomb(model_bytes, 8_000_000)  # 1.6 GB of templates in about 1.5 MB


def test_a_zip_bomb_is_refused_before_it_is_decompressed(bomb, tmp_path, monkeypatch):
    assert len(bomb) < 2_000_000
    with zipfile.ZipFile(io.BytesIO(bomb)) as archive:
        assert archive.getinfo("templates.npy").file_size > 1_500_000_000
    decompressed = []
    original = zipfile.ZipExtFile.read

    def counting_read(self, n=-1):
        data = original(self, n)
        decompressed.append(len(data))
        if sum(decompressed) > 64 << 20:
            pytest.fail("decompressed more than 64 MB of a 2 MB file")
        return data

    monkeypatch.setattr(zipfile.ZipExtFile, "read", counting_read)
    with pytest.raises(ModelFileError, match=r"templates\.npy.*declares 1\.6 GB"):
        load_agent(write(tmp_path, bomb))
    assert sum(decompressed) < 1 << 20


def test_a_declared_shape_must_be_what_the_header_s_configuration_needs(model_bytes, tmp_path):
    # A declared shape must be what the header's configuration needs, checked before reading.
    def wide(arrays):
        arrays["templates"] = np.zeros((2, 100_000))
        arrays["confidence"], arrays["age"] = np.zeros(2), np.zeros(2, dtype=np.int64)

    with pytest.raises(ModelFileError, match=r"templates\.npy declares shape \(2, 100000\)"):
        load_agent(write(tmp_path, rewrite(model_bytes, array_change=wide)))


def test_an_entry_whose_size_disagrees_with_its_npy_header_is_refused(model_bytes, tmp_path):
    # The zip directory says 1 MB, the .npy header says 10 rows: one of them lies.
    data = rewrite(model_bytes)
    with zipfile.ZipFile(io.BytesIO(data)) as archive:
        info = archive.getinfo("age.npy")
        content = archive.read("age.npy")
    head = _npy_header((10,), "<i8")
    forged = head + bytes(len(content) - len(head)) if len(content) > len(head) else head
    forged += bytes(1 << 20)
    buffer = io.BytesIO()
    with (
        zipfile.ZipFile(io.BytesIO(data)) as source,
        zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as out,
    ):
        for item in source.infolist():
            out.writestr(
                item.filename, forged if item.filename == info.filename else source.read(item)
            )
    with pytest.raises(ModelFileError, match=r"age\.npy holds .* bytes, its \.npy header"):
        load_agent(write(tmp_path, buffer.getvalue()))


@pytest.mark.parametrize(
    "change",
    [
        {"n_actions": 10**8},
        {"observation_space": {"type": "Discrete", "n": 10**9, "start": 0}},
    ],
    ids=["1e8 actions", "Discrete(1e9) observations"],
)
def test_header_counts_asking_for_a_huge_network_are_refused(change, model_bytes, tmp_path):
    # No array declares anything large here: the header's own counts size the network.
    model = write(tmp_path, rewrite(model_bytes, lambda h: h.update(change)))
    with pytest.raises(ModelFileError, match=r"a network of \d+ inputs .* above the cap"):
        load_agent(model)


def test_a_huge_environment_in_the_env_kwargs_is_refused_at_once(model_bytes, tmp_path):
    # 44 kB of model asking for a 100,000 x 100,000 minefield made `play` reach 7.8 GB. The
    # environments cap `size` (MAX_SIZE); here play runs with 2 GB of address space at most.
    spec = {"id": "flfalcon/Minefield-v0", "kwargs": {"size": 100_000}, "seed": 0}
    model = write(tmp_path, with_env_spec(model_bytes, spec))

    def limit_memory():
        resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))

    result = subprocess.run(
        [sys.executable, "-m", "flfalcon.cli", "play", str(model), "--episodes", "1"],
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=limit_memory,
        env={**os.environ, "FLFALCON_KERNELS": "numpy"},
    )
    assert result.returncode == 2, result.stderr[-2000:]
    assert "Traceback" not in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert "env_spec.kwargs.size = 100000 is above the cap of 256" in result.stderr


@pytest.mark.parametrize("env_id", ["flfalcon/Minefield-v0", "flfalcon/PursuitEvasion-v0"])
def test_the_grid_environments_cap_their_size(env_id):
    with pytest.raises(ValueError, match="size must be an integer from .* to 256, got 257"):
        gym.make(env_id, size=257)
    assert gym.make(env_id, size=256).unwrapped.size == 256


# ================================================================ Medium 9: the rest of the file


@pytest.mark.parametrize("seed", ["abc", -5, [1], 1.5, True])
def test_a_bad_env_spec_seed_is_a_model_file_error(seed, model_bytes, tmp_path, capsys):
    spec = {"id": "flfalcon/Minefield-v0", "kwargs": SMALL_MINEFIELD, "seed": seed}
    model = write(tmp_path, with_env_spec(model_bytes, spec))
    with pytest.raises(ModelFileError, match=r"env_spec.*seed"):
        load_agent(model)
    assert main(["play", str(model), "--episodes", "1"]) == 2
    assert "cannot load the model" in one_line_error(capsys)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("{bad", "is not valid JSON"),
        ("[" * 100_000 + "]" * 100_000, "is nested too deeply"),
        ('["flfalcon/Minefield-v0"]', "must be a JSON object"),
        ('{"id": "flfalcon/Minefield-v0", "seed": -5}', "seed"),
        ('{"id": 3}', "id"),
    ],
)
def test_a_bad_sidecar_is_one_line(content, message, model_bytes, tmp_path, capsys):
    model = write(tmp_path, with_env_spec(model_bytes, None))
    Path(f"{model}.env.json").write_text(content)
    assert main(["play", str(model), "--episodes", "1"]) == 2
    error = one_line_error(capsys)
    assert "mf.npz.env.json" in error and message in error


def test_a_header_nested_100000_deep_is_a_model_file_error(model_bytes, tmp_path, capsys):
    text = ("[" * 100_000 + "]" * 100_000).encode()
    buffer = io.BytesIO()
    np.savez(buffer, header=np.frombuffer(text, dtype=np.uint8))
    model = write(tmp_path, buffer.getvalue())
    with pytest.raises(ModelFileError, match="header is nested too deeply"):
        load_agent(model)
    assert main(["play", str(model)]) == 2
    one_line_error(capsys)


# ================================================================ Medium 13: GIF streaming


def _play_gif(model: Path, out: Path, episodes: int) -> int:
    """Peak traced memory (bytes) of `play --render gif` for ``episodes`` episodes."""
    tracemalloc.start()
    try:
        argv = ["play", str(model), "--render", "gif", "--out", str(out)]
        assert main([*argv, "--episodes", str(episodes)]) == 0
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_play_gif_memory_does_not_grow_with_the_episodes(model_bytes, tmp_path, capsys):
    # 20 steps of 8 x 8 cells at 32 px: 196 kB a frame, 4.7 MB an episode if frames are kept.
    model = write(tmp_path, model_bytes)
    _play_gif(model, tmp_path / "warm.gif", 1)  # imports, caches, compiled kernels
    few = _play_gif(model, tmp_path / "few.gif", 1)
    many = _play_gif(model, tmp_path / "many.gif", 6)
    assert many - few < 1_000_000, f"{few=} {many=}"
    capsys.readouterr()


def test_play_gif_frames_are_the_rendered_frames(model_bytes, tmp_path, capsys):
    from PIL import Image, ImageSequence

    model = write(tmp_path, model_bytes)
    gif = tmp_path / "p.gif"
    argv = ["play", str(model), "--render", "gif", "--out", str(gif), "--episodes", "2"]
    assert main([*argv, "--fps", "5"]) == 0
    assert f"wrote {gif}" in capsys.readouterr().out
    # The same episodes, replayed by hand.
    agent = load_agent(model)
    env = gym.make("flfalcon/Minefield-v0", render_mode="rgb_array", **SMALL_MINEFIELD)
    expected, durations = [], []
    for episode in range(2):
        obs, info = env.reset(seed=1 if episode == 0 else None)
        done = False
        while True:
            expected.append(env.render())
            durations.append(200)
            if done:
                break
            obs, _, terminated, truncated, info = env.step(agent.predict(obs, info))
            done = terminated or truncated
        durations[-1] = 800  # the last frame of an episode is held
    with Image.open(gif) as image:
        frames = [
            (np.asarray(f.convert("RGB")), f.info["duration"])
            for f in ImageSequence.Iterator(image)
        ]
    assert len(frames) == len(expected)
    for (pixels, duration), want, want_duration in zip(frames, expected, durations, strict=True):
        assert np.array_equal(pixels, want) and duration == want_duration


# ================================================================ Low


def test_tampered_ages_are_refused_on_load(model_bytes, tmp_path):
    # uint64 max loaded (as int64 -1), and the agent could then not be saved and reloaded.
    def huge(arrays):
        arrays["age"] = np.full(arrays["age"].shape, np.iinfo(np.uint64).max, dtype=np.uint64)

    with pytest.raises(ModelFileError, match="age"):
        load_agent(write(tmp_path, rewrite(model_bytes, array_change=huge)))

    def older_than_training(arrays):
        arrays["age"] = arrays["age"] + 10**6

    with pytest.raises(ModelFileError, match=r"ages up to \d+ trials, but .* trained for 3"):
        load_agent(write(tmp_path, rewrite(model_bytes, array_change=older_than_training)))


def test_set_state_refuses_ages_beyond_int64():
    from flfalcon import FusionART

    net = FusionART((2, 2, 2))
    huge = np.full(3, np.iinfo(np.uint64).max, dtype=np.uint64)
    with pytest.raises(ValueError, match="age must fit in int64"):
        net.set_state(np.ones((3, 6)), np.ones(3), huge)
    assert net.n_nodes == 0


def test_the_age_bound_holds_for_every_saved_agent(model_bytes, tmp_path):
    agent = load_agent(write(tmp_path, model_bytes))
    env = gym.make("flfalcon/Minefield-v0", **SMALL_MINEFIELD)
    agent.learn(env, 4)
    again = load_agent(agent.save(tmp_path / "again.npz"))
    assert again.network.get_state()["age"].max() <= again._trials_done == 7


def test_play_gif_to_a_text_file_is_refused_before_the_episodes(model_bytes, tmp_path, capsys):
    model = write(tmp_path, model_bytes)
    argv = ["play", str(model), "--render", "gif", "--out", str(tmp_path / "x.txt")]
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert "episode" not in captured.out
    assert "--out x.txt" in captured.err or ".gif" in captured.err
    assert len(captured.err.strip().splitlines()) == 1 and "Traceback" not in captured.err
    assert not (tmp_path / "x.txt").exists()


def test_play_on_an_environment_without_ansi_is_refused_before_the_episodes(tmp_path, capsys):
    env = gym.make("CartPole-v1")
    agent = make_agent("q-learning", env, seed=0)
    agent.learn(env, 1, seed=0)
    model = agent.save(tmp_path / "cartpole.npz")
    assert main(["play", str(model), "--episodes", "1"]) == 2
    captured = capsys.readouterr()
    assert "episode" not in captured.out
    assert "CartPole-v1 has no 'ansi' render mode" in captured.err
    assert len(captured.err.strip().splitlines()) == 1 and "Traceback" not in captured.err


def test_max_episode_steps_is_saved_and_replayed(tmp_path, capsys):
    model = tmp_path / "short.npz"
    argv = ["train", "flfalcon/Minefield-v0", "--agent", "q-learning", "--trials", "3"]
    argv += ["--save", str(model), "--env-kwargs", "max_episode_steps=2 size=8"]
    assert main(argv) == 0
    assert load_agent(model).env_spec["max_episode_steps"] == 2
    capsys.readouterr()
    assert main(["play", str(model), "--episodes", "3", "--out", str(tmp_path / "p.txt")]) == 0
    text = (tmp_path / "p.txt").read_text()
    steps = [int(line.split(" after ")[1].split()[0]) for line in text.splitlines() if ": " in line]
    assert len(steps) == 3 and max(steps) <= 2
    assert "step 3" not in text


def test_a_model_saved_before_max_episode_steps_existed_still_plays(model_bytes, tmp_path):
    model = write(tmp_path, model_bytes)
    assert "max_episode_steps" not in load_agent(model).env_spec
    assert main(["play", str(model), "--episodes", "1", "--out", str(tmp_path / "p.txt")]) == 0


# ================================================================ issue 13: no import cycle


def _module_imports(package: Path) -> dict[str, set[str]]:
    """Every module of the package and the package modules it imports (anywhere in it)."""
    modules: dict[str, Path] = {}
    for path in package.rglob("*.py"):
        parts = list(path.relative_to(package.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        modules[".".join(parts)] = path
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        is_package = path.name == "__init__.py"
        edges = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = name.split(".") if is_package else name.split(".")[:-1]
                    anchor = anchor[: len(anchor) - node.level + 1]
                    base = ".".join([*anchor, *([base] if base else [])])
                # `from package import submodule` depends on the submodule.
                targets = [
                    f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                    for a in node.names
                ]
            else:
                continue
            edges.update(t for t in targets if t in modules and t != name)
        graph[name] = edges
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    found, state, stack = [], {}, []

    def visit(node: str) -> None:
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == "open":
                found.append([*stack[stack.index(nxt) :], nxt])
            elif nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node)
    return found


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_the_package_has_no_import_cycle():
    # Imports inside functions count too: a deferred import hides a cycle, it does not remove it.
    graph = _module_imports(REPO / "src" / "flfalcon")
    assert "flfalcon.agents.base" in graph and "flfalcon.cli" in graph
    assert _cycles(graph) == []


def test_a_model_file_of_today_s_format_still_loads(model_bytes, tmp_path):
    # The format is unchanged: same entries, same header keys, and it loads.
    with np.load(io.BytesIO(model_bytes)) as archive:
        assert sorted(archive.files) == ["age", "confidence", "header", "templates"]
        header = json.loads(archive["header"].tobytes())
    assert header["format"] == "flfalcon-agent" and header["format_version"] == 1
    agent = load_agent(write(tmp_path, model_bytes))
    again = agent.save(tmp_path / "again.npz").read_bytes()
    with np.load(io.BytesIO(again)) as archive:
        assert json.loads(archive["header"].tobytes()) == header
