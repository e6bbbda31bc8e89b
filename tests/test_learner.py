"""Batched MADDPG learner (uavsec.learner): shapes, networks vs a per-agent reference, targets,
buffer, checkpoints, safe loading, determinism and a small learning problem."""
from __future__ import annotations

import copy
import dataclasses
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from uavsec.config import TrainConfig
from uavsec.errors import InputFileError
from uavsec.learner import MADDPG, Batch, ReplayBuffer, load_policy, resolve_precision, safe_torch_load
from uavsec.learner.reference import RefMADDPG

A, D, ACT = 3, 16, 3
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _one_thread():
    """Tiny networks gain nothing from a second thread, and on a shared 2-core machine a busy
    second core makes OpenMP barriers stall (10x slower); the benchmark measures threads."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def small_cfg(**kw) -> TrainConfig:
    base = {"hidden": (32, 16), "batch_size": 64, "buffer_size": 1000, "learning_starts": 0, "precision": "fp32"}
    return dataclasses.replace(TrainConfig(), **(base | kw))


def fill(buf: ReplayBuffer, n: int, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(n):
        buf.add(rng.random((buf.num_agents, buf.obs_dim)), rng.uniform(-1, 1, (buf.num_agents, ACT)),
                rng.normal(size=buf.num_agents), rng.random((buf.num_agents, buf.obs_dim)),
                rng.random(buf.num_agents) < 0.1, rng.random(buf.num_agents) < 0.9)


def random_batch(B: int = 64, seed: int = 0) -> Batch:
    g = torch.Generator().manual_seed(seed)
    return Batch(obs=torch.rand(B, A, D, generator=g), act=torch.rand(B, A, ACT, generator=g) * 2 - 1,
                 rew=torch.randn(B, A, generator=g), next_obs=torch.rand(B, A, D, generator=g),
                 done=(torch.rand(B, A, generator=g) < 0.1).float(),
                 active=(torch.rand(B, A, generator=g) < 0.9).float())


def all_tensors(m: MADDPG) -> list[torch.Tensor]:
    return [p.detach().clone() for net in (m.actor, m.critic, m.target_actor, m.target_critic)
            for p in net.parameters()]


# ---------------------------------------------------------------- acting

def test_action_shape_and_range():
    m = MADDPG(A, D, train=small_cfg(noise_sigma=5.0), seed=0)
    obs = np.random.default_rng(0).random((A, D))
    det = m.act(obs, explore=False)
    assert det.shape == (A, ACT) and det.dtype == np.float64
    assert np.all(np.abs(det) < 1)
    noisy = np.stack([m.act(obs, explore=True) for _ in range(20)])
    assert np.all(noisy >= -1) and np.all(noisy <= 1)
    assert np.any(noisy == 1.0) and np.any(noisy == -1.0)  # sigma = 5: clipping must happen
    assert np.array_equal(m.act(obs, explore=False), det)  # deterministic without noise


# ---------------------------------------------------------------- networks vs an independent per-agent computation

def _ref_expand(o: torch.Tensor, w: torch.Tensor, b: torch.Tensor, dims: list[int]) -> torch.Tensor:
    """Per-agent expansion: scalar j -> nn.Linear(1, dims[j]) with weights taken from the stacked slices."""
    parts, c, n_raw = [o[:, :-3]], 0, o.shape[1] - 3
    for j, n in enumerate(dims):
        parts.append(F.linear(o[:, n_raw + j: n_raw + j + 1], w[c: c + n, None], b[c: c + n]))
        c += n
    return torch.cat(parts, 1)


def _ref_mlp(x: torch.Tensor, net, i: int) -> torch.Tensor:
    n = len(net.weights)
    for k, (w, b) in enumerate(zip(net.weights, net.biases)):
        x = F.linear(x, w[i].t(), b[i, 0])
        x = torch.relu(x) if k < n - 1 else x
    return x


def test_batched_networks_equal_per_agent_reference():
    t = small_cfg(expand_dims=[2, 3, 1])
    m = MADDPG(A, D, train=t, seed=3)
    bt = random_batch(32)
    with torch.no_grad():
        mu = m.actor(bt.obs.transpose(0, 1))
        q = m.critic(bt.obs, bt.act)
        own = torch.rand(A, 32, ACT, generator=torch.Generator().manual_seed(9)) * 2 - 1
        q_own = m.critic.forward_own(bt.obs, bt.act, own)
        for i in range(A):
            ac, cr = m.actor, m.critic
            x = _ref_expand(bt.obs[:, i], ac.expand.weight[i], ac.expand.bias[i], t.expand_dims)
            assert x.shape[1] == D - 3 + 6
            torch.testing.assert_close(mu[i], torch.tanh(_ref_mlp(x, ac.mlp, i)), rtol=1e-5, atol=1e-6)
            xs = [_ref_expand(bt.obs[:, j], cr.expand.weight[i], cr.expand.bias[i], t.expand_dims) for j in range(A)]
            xc = torch.cat(xs + [bt.act[:, j] for j in range(A)], 1)
            torch.testing.assert_close(q[i], _ref_mlp(xc, cr.mlp, i)[:, 0], rtol=1e-5, atol=1e-5)
            acts = [own[i] if j == i else bt.act[:, j] for j in range(A)]  # slot i replaced
            xo = torch.cat(xs + acts, 1)
            torch.testing.assert_close(q_own[i], _ref_mlp(xo, cr.mlp, i)[:, 0], rtol=1e-5, atol=1e-5)


def _max_diff_to_reference(m: MADDPG, ref: RefMADDPG) -> float:
    worst = 0.0
    for name in ("actor", "critic", "target_actor", "target_critic"):
        stacked = getattr(m, name)
        for i, ag in enumerate(ref.agents):
            net = getattr(ag, name)
            lins = [x for x in net.net if isinstance(x, torch.nn.Linear)]
            for lin, w, b in zip(lins, stacked.mlp.weights, stacked.mlp.biases):
                worst = max(worst, float((lin.weight - w[i].t()).abs().max().detach()),
                            float((lin.bias - b[i, 0]).abs().max().detach()))
            exp_w = torch.cat([lin.weight[:, 0] for lin in net.expand.lins])
            worst = max(worst, float((exp_w - stacked.expand.weight[i]).abs().max().detach()))
    return worst


@pytest.mark.parametrize(("clip", "penalty", "reward_scale"), [(0.5, 1e-3, 10.0), (0.0, 0.0, 1.0), (0.5, 0.1, 1.0)],
                         ids=["paper-fixes-clipping", "plain-maddpg", "strong-penalty"])
def test_update_equals_per_agent_reference_update_float64(clip: float, penalty: float, reward_scale: float):
    """The per-agent MADDPG of uavsec.learner.reference (nn.Linear, one Adam and one clip_grad_norm_ per
    network, loops) gives the same three updates, in float64 to 1e-12: the batched losses, the
    per-agent clipping (rewards x10 make it bite) and the actor penalty are exactly the textbook ones."""
    t = small_cfg(grad_clip=clip, actor_preact_penalty=penalty)
    m = MADDPG(A, D, train=t, seed=5).to(torch.float64)
    ref = RefMADDPG(A, D, ACT, t)
    for ag in ref.agents:
        for net in (ag.actor, ag.critic, ag.target_actor, ag.target_critic):
            net.to(torch.float64)
    ref.load_from(m)
    bt = random_batch(64, seed=1)
    bt = Batch(*(x.double() for x in bt))._replace(rew=bt.rew.double() * reward_scale)
    for _ in range(3):
        m.update(bt)
        ref.update(bt)
    assert _max_diff_to_reference(m, ref) < 1e-12


def test_update_equals_per_agent_reference_update_float32():
    t = small_cfg()
    m = MADDPG(A, D, train=t, seed=5)
    ref = RefMADDPG(A, D, ACT, t)
    ref.load_from(m)
    bt = random_batch(64, seed=1)
    for _ in range(3):
        m.update(bt)
        ref.update(bt)
    assert _max_diff_to_reference(m, ref) < 2e-5


def test_bf16_update_stays_close_to_fp32():
    """Same weights, same 20 batches, bf16 autocast vs fp32: the trained weights stay close.

    bfloat16 keeps 8 bits of mantissa (relative rounding 2^-9 = 0.2%), so one forward pass of
    a 3-layer net carries ~1% relative error in Q; Adam normalises the gradient, so every step
    moves a weight by about lr = 1e-3 either way and a rounding difference can flip at most the
    direction of a step. After 20 steps the weights may differ by <= 20 lr = 0.02, and the
    actors' outputs by a few percent; much larger would mean a real bug (a loss or target in bf16).
    """
    t32, t16 = small_cfg(), small_cfg(precision="bf16")
    m32, m16 = MADDPG(A, D, train=t32, seed=5), MADDPG(A, D, train=t16, seed=5)
    batches = [random_batch(64, seed=s) for s in range(20)]
    first16 = m16.update(batches[0])
    first32 = m32.update(batches[0])
    for b in batches[1:]:
        m32.update(b)
        m16.update(b)
    for x, y in zip(all_tensors(m32), all_tensors(m16)):
        assert float((x - y).abs().max()) < 20 * t32.lr_actor
    torch.testing.assert_close(first16[1], first32[1], rtol=0.05, atol=1e-3)   # the first critic loss
    obs = np.random.default_rng(3).random((A, D))
    assert np.abs(m16.act(obs, explore=False) - m32.act(obs, explore=False)).max() < 0.05
    assert all(p.dtype == torch.float32 for p in m16.actor.parameters())       # float32 master weights
    assert all(s["exp_avg"].dtype == torch.float32 for s in m16.critic_opt.state.values())


def test_bf16_is_deterministic():
    def run() -> list[torch.Tensor]:
        m = MADDPG(A, D, train=small_cfg(precision="bf16"), seed=2)
        for s in range(3):
            m.update(random_batch(64, seed=s))
        return all_tensors(m)
    assert all(torch.equal(x, y) for x, y in zip(run(), run()))


def test_precision_auto_resolves_by_hardware(monkeypatch):
    assert resolve_precision("fp32") == ("fp32", None) and resolve_precision("bf16") == ("bf16", None)
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: True)
    assert resolve_precision("auto", "cpu") == ("bf16", None)
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: False)
    precision, note = resolve_precision("auto", "cpu")
    assert precision == "fp32" and "\n" not in note and "AMX" in note
    assert resolve_precision("auto", "cuda") == ("bf16", None)


def test_saturated_actor_recovers_with_the_penalty():
    """Pre-tanh outputs pushed to +-20 (tanh = +-1 exactly in float32, so -Q gives no gradient):
    with the pre-activation penalty the actor leaves saturation; without it, it stays."""
    def saturation_after(penalty: float) -> float:
        m = MADDPG(A, D, train=small_cfg(actor_preact_penalty=penalty), seed=0)
        with torch.no_grad():
            m.actor.mlp.biases[-1].fill_(20.0)
        for s in range(200):
            m.update(random_batch(64, seed=s))
        with torch.no_grad():
            lam = m.actor(random_batch(256, seed=999).obs.transpose(0, 1))
        return float((lam.abs() > 0.999).float().mean())
    assert saturation_after(0.0) == 1.0
    assert saturation_after(0.1) < 0.5


# ---------------------------------------------------------------- update mechanics

def test_targets_follow_by_tau():
    t = small_cfg(tau=0.25)
    m = MADDPG(A, D, train=t, seed=0)
    with torch.no_grad():  # make targets differ from the online nets first
        for p in [*m.target_actor.parameters(), *m.target_critic.parameters()]:
            p.add_(0.5)
    old = [p.clone() for p in m._target]
    m.update(random_batch())
    for o, p, tgt in zip(old, m._online, m._target):
        expected = 0.75 * o + 0.25 * p
        torch.testing.assert_close(tgt, expected, rtol=0, atol=1e-6)
        assert not torch.allclose(tgt, p)


def test_actor_step_does_not_change_critics():
    m = MADDPG(A, D, train=small_cfg(), seed=0)
    bt = random_batch()
    m.critic_step(bt)
    critic = [p.clone() for p in m.critic_params]
    grads = [p.grad.clone() for p in m.critic_params]
    actor = [p.clone() for p in m.actor_params]
    m.actor_step(bt)
    for c, p, g in zip(critic, m.critic_params, grads):
        assert torch.equal(c, p) and torch.equal(g, p.grad)
    assert all(not torch.equal(a, p) for a, p in zip(actor, m.actor_params))


def test_inactive_transitions_do_not_count():
    m1 = MADDPG(A, D, train=small_cfg(), seed=0)
    m2 = copy.deepcopy(m1)
    bt = random_batch()
    rew2 = bt.rew.clone()
    rew2[bt.active == 0] += 1000.0  # garbage where the agent was not flying
    c1 = m1.critic_step(bt)
    c2 = m2.critic_step(bt._replace(rew=rew2))
    torch.testing.assert_close(c1, c2)
    for p1, p2 in zip(m1.critic_params, m2.critic_params):
        torch.testing.assert_close(p1.grad, p2.grad)


def test_deepcopy_is_an_independent_learner_in_the_same_state():
    m1 = MADDPG(A, D, train=small_cfg(), seed=0)
    m1.update(random_batch(seed=1))
    m2 = copy.deepcopy(m1)
    bt = random_batch(seed=2)
    m1.update(bt)
    m2.update(bt)
    for p1, p2 in zip(m1._online + m1._target, m2._online + m2._target):
        assert torch.equal(p1, p2) and p1.data_ptr() != p2.data_ptr()
    m2.update(random_batch(seed=3))   # the copy's optimizers step the copy's networks, not the original's
    assert not torch.equal(m1.actor_params[0], m2.actor_params[0])
    assert not torch.equal(m1.critic_params[0], m2.critic_params[0])


def test_losses_popped_per_agent():
    m = MADDPG(A, D, train=small_cfg(), seed=0)
    assert np.all(np.isnan(m.pop_losses()["actor_loss"]))
    a1, c1 = m.update(random_batch(seed=1))
    a2, c2 = m.update(random_batch(seed=2))
    out = m.pop_losses()
    assert out["actor_loss"].shape == (A,) and out["critic_loss"].shape == (A,)
    np.testing.assert_allclose(out["critic_loss"], ((c1 + c2) / 2).numpy(), rtol=1e-6)
    np.testing.assert_allclose(out["actor_loss"], ((a1 + a2) / 2).numpy(), rtol=1e-6)
    assert np.all(np.isnan(m.pop_losses()["critic_loss"]))


def test_step_update_waits_for_a_batch():
    t = small_cfg(updates_per_step=2)
    m = MADDPG(A, D, train=t, seed=0)
    buf = ReplayBuffer(t.buffer_size, A, D, seed=0)
    fill(buf, t.batch_size - 1)
    before = all_tensors(m)
    assert m.step_update(buf) is False
    assert all(torch.equal(x, y) for x, y in zip(before, all_tensors(m)))
    fill(buf, 1)
    assert m.step_update(buf) is True
    assert m._loss_count == 2


# ---------------------------------------------------------------- buffer

def test_buffer_fifo_wraparound():
    buf = ReplayBuffer(5, 2, 4, act_dim=3, seed=0)
    for k in range(7):
        buf.add(np.full((2, 4), k), np.zeros((2, 3)), np.array([k, -k]), np.full((2, 4), k + 0.5),
                np.zeros(2), np.ones(2))
    assert len(buf) == 5 and buf.pos == 2
    assert buf.latest(5).rew[:, 0].tolist() == [2, 3, 4, 5, 6]  # 0 and 1 were replaced
    assert sorted(buf.storage[:, buf._cuts[2]].tolist()) == [2, 3, 4, 5, 6]
    s = buf.sample(200)
    assert set(s.rew[:, 0].tolist()) == {2.0, 3.0, 4.0, 5.0, 6.0}
    torch.testing.assert_close(s.next_obs[:, 1, 0], s.rew[:, 0] + 0.5)
    torch.testing.assert_close(s.rew[:, 1], -s.rew[:, 0])
    assert s.obs.shape == (200, 2, 4) and s.act.shape == (200, 2, 3) and s.done.shape == (200, 2)


def test_buffer_state_mismatch_is_a_clear_error():
    a = ReplayBuffer(10, 3, 16)
    fill(a, 4)
    with pytest.raises(InputFileError, match="capacity"):
        ReplayBuffer(20, 3, 16).load_state_dict(a.state_dict())


# ---------------------------------------------------------------- checkpoints and determinism

def test_state_dict_roundtrip_then_identical_updates(tmp_path):
    t = small_cfg()
    m = MADDPG(A, D, train=t, seed=0)
    buf = ReplayBuffer(t.buffer_size, A, D, seed=1)
    fill(buf, 150)
    for _ in range(3):
        m.step_update(buf)
        m.act(np.ones((A, D)), explore=True)
    torch.save({"learner": m.state_dict(), "buffer": buf.state_dict()}, tmp_path / "ck.pt")
    state = torch.load(tmp_path / "ck.pt", weights_only=True)
    m2 = MADDPG(A, D, train=t, seed=99)
    buf2 = ReplayBuffer(t.buffer_size, A, D, seed=98)
    m2.load_state_dict(state["learner"])
    buf2.load_state_dict(state["buffer"])
    for _ in range(4):
        fill(buf, 1, seed=7)
        fill(buf2, 1, seed=7)
        m.step_update(buf)
        m2.step_update(buf2)
        assert np.array_equal(m.act(np.ones((A, D)), True), m2.act(np.ones((A, D)), True))
    assert all(torch.equal(x, y) for x, y in zip(all_tensors(m), all_tensors(m2)))
    for o1, o2 in ((m.actor_opt, m2.actor_opt), (m.critic_opt, m2.critic_opt)):
        for p1, p2 in zip(o1.param_groups[0]["params"], o2.param_groups[0]["params"]):
            assert torch.equal(o1.state[p1]["exp_avg_sq"], o2.state[p2]["exp_avg_sq"])
    l1, l2 = m.pop_losses(), m2.pop_losses()
    assert np.array_equal(l1["critic_loss"], l2["critic_loss"])


def test_same_seed_same_result_different_seed_differs():
    def run(seed: int) -> tuple[list[torch.Tensor], np.ndarray]:
        t = small_cfg()
        m = MADDPG(A, D, train=t, seed=seed)
        buf = ReplayBuffer(t.buffer_size, A, D, seed=seed)
        fill(buf, 100)
        acts = [m.act(np.full((A, D), 0.3), explore=True) for _ in range(3)]
        for _ in range(5):
            m.step_update(buf)
        return all_tensors(m), np.stack(acts)
    (w1, a1), (w2, a2), (w3, a3) = run(4), run(4), run(5)
    assert np.array_equal(a1, a2) and all(torch.equal(x, y) for x, y in zip(w1, w2))
    assert not np.array_equal(a1, a3) and not torch.equal(w1[2], w3[2])


def test_policy_export_and_load(tmp_path):
    m = MADDPG(A, D, train=small_cfg(), seed=0)
    m.update(random_batch())
    m.export_policy(tmp_path / "policy.pt")
    pol = load_policy(tmp_path / "policy.pt")
    obs = np.random.default_rng(1).random((A, D))
    assert np.array_equal(pol.act(obs), m.act(obs, explore=False))
    other = MADDPG(A, D, train=small_cfg(), seed=1)
    other.load_policy_state(torch.load(tmp_path / "policy.pt", weights_only=True))
    assert np.array_equal(other.act(obs, explore=False), m.act(obs, explore=False))
    torch.save({"something": torch.zeros(1)}, tmp_path / "other.pt")
    with pytest.raises(InputFileError, match="other.pt"):
        load_policy(tmp_path / "other.pt")
    with pytest.raises(InputFileError, match="missing.pt: policy file not found"):
        load_policy(tmp_path / "missing.pt")
    (tmp_path / "garbage.pt").write_bytes(b"not a torch file")
    with pytest.raises(InputFileError, match="garbage.pt"):
        load_policy(tmp_path / "garbage.pt")
    bigger = MADDPG(A, D + 1, train=small_cfg(), seed=0)
    with pytest.raises(InputFileError, match="does not match"):
        bigger.load_policy_state(torch.load(tmp_path / "policy.pt", weights_only=True))


class _Payload:
    """Unpickling this would call open(marker, 'w'), i.e. create a file: code execution."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


@pytest.mark.parametrize("writer", ["torch", "pickle"])
def test_crafted_pickle_is_rejected(tmp_path, writer):
    marker = tmp_path / "pwned"
    evil = tmp_path / "evil.pt"
    payload = {"format": "uavsec-policy/1", "actor": _Payload(marker)}
    if writer == "torch":
        torch.save(payload, evil)
    else:
        evil.write_bytes(pickle.dumps(payload, protocol=2))
    assert not marker.exists()
    for loader in (lambda: load_policy(evil), lambda: safe_torch_load(evil, "checkpoint")):
        with pytest.raises(InputFileError) as info:
            loader()
        msg = str(info.value)
        assert "evil.pt" in msg and "refused" in msg and "\n" not in msg
    assert not marker.exists()


# ---------------------------------------------------------------- learning

TARGETS = np.array([[0.5, -0.3, 0.7], [-0.6, 0.2, 0.0], [0.1, 0.8, -0.4]])


def _close_to_targets(act: np.ndarray) -> bool:
    err = np.abs(act - TARGETS)
    return bool(err.max() < 0.3 and err.mean() < 0.12)


def test_learns_a_one_step_problem():
    """reward_i = -||a_i - target_i||^2, gamma = 0, off-policy uniform data: actors must find their targets.

    (A small actor rate: with lr 1e-3 the tanh outputs saturate before the critic is accurate,
    the classic DDPG failure, and Adam's second-moment memory then keeps them there for long.)
    """
    t = small_cfg(gamma=0.0, hidden=[64, 64], batch_size=128, lr_actor=1e-4, lr_critic=3e-3)
    m = MADDPG(A, D, train=t, seed=0)
    buf = ReplayBuffer(2000, A, D, seed=0)
    rng = np.random.default_rng(0)
    obs = rng.random((A, D))
    for _ in range(2000):
        a = rng.uniform(-1, 1, (A, ACT))
        buf.add(obs, a, -((a - TARGETS) ** 2).sum(1), obs, np.ones(A), np.ones(A))
    assert not _close_to_targets(m.act(obs, explore=False))  # the untrained policy fails
    assert not any(_close_to_targets(rng.uniform(-1, 1, (A, ACT))) for _ in range(100))  # random fails
    for _ in range(600):
        m.update(buf.sample(t.batch_size))
    assert _close_to_targets(m.act(obs, explore=False)), m.act(obs, explore=False)
    m.pop_losses()
    for _ in range(20):
        m.critic_step(buf.sample(t.batch_size))
    assert np.all(m.critic_step(buf.sample(t.batch_size)).numpy() < 0.02)  # the critics fit the reward


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_update_matches_cpu():
    t = small_cfg()
    mc, mg = MADDPG(A, D, train=t, seed=0), MADDPG(A, D, train=t, seed=0, device="cuda")
    bt = random_batch()
    mc.update(bt)
    mg.update(Batch(*(x.cuda() for x in bt)))
    for x, y in zip(all_tensors(mc), all_tensors(mg)):
        torch.testing.assert_close(x, y.cpu(), rtol=0, atol=1e-4)
    buf = ReplayBuffer(200, A, D, seed=0, device="cuda")
    fill(buf, 100)
    assert mg.step_update(buf)
    assert mg.act(np.zeros((A, D))).shape == (A, ACT)
    assert np.all(np.isfinite(mg.pop_losses()["critic_loss"]))


def test_learning_starts_after_the_warm_up():
    """``learning_starts``: no update before the buffer holds that many transitions, even with a full batch."""
    t = small_cfg(learning_starts=300)
    m = MADDPG(A, D, train=t, seed=0)
    buf = ReplayBuffer(t.buffer_size, A, D, seed=0)
    fill(buf, 299)
    assert m.warming_up(buf) and m.step_update(buf) is False
    fill(buf, 1)
    assert not m.warming_up(buf) and m.step_update(buf) is True


def test_warm_up_actions_are_uniform_and_seeded():
    m1, m2 = MADDPG(A, D, train=small_cfg(), seed=4), MADDPG(A, D, train=small_cfg(), seed=4)
    obs = np.full((A, D), 0.5)
    acts = np.stack([m1.act(obs, uniform=True) for _ in range(400)])
    assert np.array_equal(acts, np.stack([m2.act(obs, uniform=True) for _ in range(400)]))
    assert acts.min() < -0.95 and acts.max() > 0.95 and abs(acts.mean()) < 0.05   # U(-1, 1), not the actor
    lam, clean = m1.act_and_actor(obs, uniform=True)
    assert np.array_equal(clean, m1.act(obs, explore=False))   # the actor's own output, for the diagnostic
