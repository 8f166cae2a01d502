"""The planner's library: scene graph, PropNet dynamics, its training, MPPI, the push planner."""

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from osf_bringup.trials import SHORT_PUSH_ACTIONS, run_trial, sample_task, short_push_task
from osf_planner.mppi import MPPI, MPPIConfig, correlated_noise, samples_for
from osf_planner.propnet.dataset import Windows
from osf_planner.propnet.graph import edges, node_features, pusher_box
from osf_planner.propnet.model import DynamicsConfig, DynamicsFileError, PropNetDynamics
from osf_planner.propnet.rotations import (
    from_heading_motion,
    heading_motion,
    quat_multiply,
    quat_to_rotvec,
    rotvec_to_quat,
    yaw_of,
)
from osf_planner.propnet.training import (
    PRESETS,
    evaluate,
    final_errors,
    learning_rate,
    reaching,
    step_loss,
)
from osf_planner.push_planner import CostConfig, PlanningError, PushPlanner, PushTarget, goal_cost
from osf_sim_bridge.world import World

BOX = (torch.tensor([-0.05, -0.03, -0.04]), torch.tensor([0.05, 0.03, 0.04]))  # 10 x 6 x 8 cm


def scene(xy, pusher_xy):
    """One scene of boxes at ``xy`` (N, 2) with the pusher at ``pusher_xy``."""
    n = len(xy)
    poses = torch.zeros(1, n, 7)
    poses[0, :, :2] = torch.tensor(xy, dtype=torch.float32)
    poses[0, :, 2], poses[0, :, 6] = 0.04, 1.0
    pusher = torch.tensor([[*pusher_xy, 0.002]], dtype=torch.float32)
    lo, hi = BOX[0].expand(1, n, 3), BOX[1].expand(1, n, 3)
    return poses, pusher, lo, hi


def test_edges_join_near_nodes_only():
    # Largest side 0.10 m: two boxes join below 0.10 + 0.03 apart; pusher (0.02 wide) below
    # (0.10 + 0.02) / 2 + 0.03 = 0.09.
    poses, pusher, lo, hi = scene([[0.0, 0.0], [0.12, 0.0], [0.0, 0.3]], [-0.08, 0.0])
    feats = node_features(poses, pusher, torch.zeros(1, 2), lo, hi, pusher_box(0.01, 0.1))
    assert feats.shape == (1, 4, 16) and feats[0, 3, 9] == 1 and feats[0, :3, 9].sum() == 0
    adj = edges(feats)[0]
    expected = torch.zeros(4, 4, dtype=torch.bool)
    for i, j in [(0, 1), (0, 3)]:
        expected[i, j] = expected[j, i] = True
    assert torch.equal(adj, expected)


def test_rotations_match_scipy():
    rng = np.random.default_rng(0)
    a, b = Rotation.random(5, random_state=1), Rotation.random(5, random_state=2)
    got = quat_multiply(torch.tensor(a.as_quat()), torch.tensor(b.as_quat())).numpy()
    assert np.allclose(Rotation.from_quat(got).as_matrix(), (a * b).as_matrix(), atol=1e-6)
    v = rng.normal(0, 1, (5, 3))
    q = rotvec_to_quat(torch.tensor(v)).numpy()
    assert np.allclose(Rotation.from_quat(q).as_matrix(), Rotation.from_rotvec(v).as_matrix(),
                       atol=1e-6)
    assert np.allclose(quat_to_rotvec(torch.tensor(q)).numpy(), Rotation.from_quat(q).as_rotvec(),
                       atol=1e-6)
    assert torch.allclose(quat_to_rotvec(rotvec_to_quat(torch.zeros(2, 3))), torch.zeros(2, 3))


def test_turning_a_window_turns_poses_pusher_and_actions_alike():
    rng = np.random.default_rng(0)
    quats = Rotation.from_euler("zyx", rng.uniform(-0.3, 0.3, (24, 3)) * [10, 1, 1]).as_quat()
    w = Windows(torch.cat([torch.as_tensor(rng.uniform(-0.2, 0.2, (2, 4, 3, 3))),
                           torch.as_tensor(quats).reshape(2, 4, 3, 4)], -1).float(),
                torch.as_tensor(rng.uniform(-0.3, 0.3, (2, 4, 3))).float(),
                torch.as_tensor(rng.uniform(-0.3, 0.3, (2, 3, 2))).float(),
                BOX[0].expand(2, 3, 3), BOX[1].expand(2, 3, 3))
    angles = torch.tensor([0.7, -2.0])
    t = w.turned(angles)
    for k, a in enumerate(angles.tolist()):
        turn = Rotation.from_euler("z", a)
        np.testing.assert_allclose(t.poses[k, ..., :3].reshape(-1, 3),
                                   turn.apply(w.poses[k, ..., :3].reshape(-1, 3)), atol=1e-6)
        np.testing.assert_allclose(t.pusher[k], turn.apply(w.pusher[k]), atol=1e-6)
        np.testing.assert_allclose(t.actions[k], turn.apply(np.pad(w.actions[k], ((0, 0), (0, 1)))
                                                            )[:, :2], atol=1e-6)
        want = (turn * Rotation.from_quat(w.poses[k, ..., 3:].reshape(-1, 4))).as_matrix()
        got = Rotation.from_quat(t.poses[k, ..., 3:].reshape(-1, 4)).as_matrix()
        np.testing.assert_allclose(got, want, atol=1e-5)


def test_motion_in_the_heading_frame_round_trips():
    motion = torch.randn(5, 6)
    heading = torch.rand(5) * 6
    back = from_heading_motion(heading_motion(motion, heading), heading)
    torch.testing.assert_close(back, motion)
    # Facing +y, a push along the table's +x is a push to the object's right (-y).
    local = heading_motion(torch.tensor([[1.0, 0, 0, 0, 0, 0]]), torch.tensor([np.pi / 2]))
    torch.testing.assert_close(local, torch.tensor([[0.0, -1.0, 0, 0, 0, 0]]), atol=1e-6,
                               rtol=0)
    yaw = yaw_of(torch.as_tensor(Rotation.from_euler("z", 2.5).as_quat()))
    assert float(yaw) == pytest.approx(2.5)


def test_model_shapes_and_the_pusher_moves_by_its_action():
    model = PropNetDynamics()
    poses, pusher, lo, hi = scene([[0.0, 0.0], [0.12, 0.0], [0.0, 0.3]], [-0.08, 0.0])
    b = 5
    actions = torch.full((b, 4, 2), 0.1)
    out, path = model.rollout(poses.expand(b, 3, 7), pusher.expand(b, 3), actions,
                              lo.expand(b, 3, 3), hi.expand(b, 3, 3))
    assert out.shape == (b, 4, 3, 7) and path.shape == (b, 4, 3)
    assert torch.allclose(torch.linalg.norm(out[..., 3:], dim=-1), torch.ones(b, 4, 3))
    expected = pusher[0, :2] + 0.1 * 50 / 240 * torch.arange(1, 5)[:, None]
    assert torch.allclose(path[0, :, :2], expected)
    # The workspace stops the pusher.
    edge = model.move_pusher(torch.tensor([[0.399, 0.0, 0.0]]), torch.tensor([[0.3, 0.0]]))
    assert float(edge[0, 0]) == pytest.approx(0.4)


def test_propagators_are_the_appendix_layers_over_concatenated_inputs():
    """Applied as sums of per-input products (the codes' parts computed once), they compute
    Linear + LeakyReLU over [code, receiver, sender] and Linear + residual + LeakyReLU over
    [code, incoming], from the same weights, gradients included."""
    from osf_planner.propnet.propagator import EdgePropagator, NodePropagator

    torch.manual_seed(3)
    h, nodes, count = 8, 5, 9
    edge_prop, node_prop = EdgePropagator(h), NodePropagator(h)
    edge_code, node_code = torch.randn(count, h), torch.randn(nodes, h)
    effect = torch.randn(nodes, h, requires_grad=True)
    receivers, senders = torch.randint(0, nodes, (count,)), torch.randint(0, nodes, (count,))
    act = torch.nn.functional.leaky_relu
    expected = act(edge_prop.linear(torch.cat([edge_code, effect[receivers], effect[senders]],
                                              -1)))
    got = edge_prop(edge_prop.fixed(edge_code), effect, receivers, senders)
    torch.testing.assert_close(got, expected)
    zero = act(edge_prop.linear(torch.cat([edge_code, torch.zeros(count, 2 * h)], -1)))
    torch.testing.assert_close(edge_prop(edge_prop.fixed(edge_code), None, receivers, senders),
                               zero)
    incoming = torch.zeros(nodes, h).index_add_(0, receivers, expected)
    expected_node = act(node_prop.linear(torch.cat([node_code, incoming], -1)) + effect)
    got_node = node_prop(node_prop.fixed(node_code), effect, got, receivers)
    torch.testing.assert_close(got_node, expected_node)
    grad, = torch.autograd.grad(got_node.sum(), effect, retain_graph=True)
    want, = torch.autograd.grad(expected_node.sum(), effect)
    torch.testing.assert_close(grad, want)


def test_skipping_what_the_pusher_cannot_reach_changes_no_motion():
    """Scenes where the pusher reaches nothing skip the network, and of the others only the
    pusher's connected component goes through it (the planner's speed): every object moves
    as when every scene and node goes through the network, chains of 4 boxes included."""
    torch.manual_seed(5)
    model = PropNetDynamics(DynamicsConfig(hidden=32))
    model.set_normalisation(torch.rand(16), torch.rand(16) + 0.5, torch.rand(6), torch.rand(6))
    dense = PropNetDynamics(DynamicsConfig(hidden=32, skip_unreached=False))
    dense.load_state_dict(model.state_dict())
    b, n = 600, 4
    poses = torch.zeros(b, n, 7)
    poses[..., :2] = (torch.rand(b, n, 2) - 0.5) * 0.4
    poses[..., 2], poses[..., 6] = 0.04, 1.0
    pusher = torch.cat([(torch.rand(b, 2) - 0.5) * 0.4, torch.full((b, 1), 0.002)], 1)
    lo, hi = BOX[0].expand(b, n, 3), BOX[1].expand(b, n, 3)
    action = (torch.rand(b, 2) - 0.5) * 0.6
    with torch.no_grad():
        fast, _ = model.step(poses, pusher, action, lo, hi)
        slow, _ = dense.step(poses, pusher, action, lo, hi)
        adj = model.graph(poses, pusher, action, lo, hi)[1]
    moved = (fast - poses).abs().amax(-1) > 1e-6
    linked = model.linked(adj)
    active = model.reached(adj).any(1)
    # The scenes hold all the cases: untouched, some objects left out, 4 in one chain.
    assert (~active).sum() > 50 and (active & ~linked.all(1)).sum() > 50
    assert linked[:, :-1].sum(1).eq(n).sum() > 5 and moved.any()
    torch.testing.assert_close(fast, slow, atol=2e-5, rtol=0)


def test_training_keeps_the_windows_where_the_pusher_reaches_an_object():
    poses, _, lo, hi = scene([[0.0, 0.0], [0.0, 0.3]], [0.0, 0.0])
    far, near = [0.3, -0.3], [-0.08, 0.0]   # the second 2 cm from the box's side
    # Three steps of 0.1 m/s toward -x: the far pusher never comes near a box.
    pusher = torch.tensor([[[x - 0.1 * k * 50 / 240, y, 0.002] for k in range(4)]
                           for x, y in (far, near)])
    both = Windows(poses[:, None].expand(2, 4, 2, 7), pusher,
                   torch.tensor([-0.1, 0.0]).expand(2, 3, 2), lo.expand(2, 2, 3),
                   hi.expand(2, 2, 3))
    assert reaching(PropNetDynamics(), both).tolist() == [False, True]


def test_the_full_preset_anneals_its_rate_and_the_appendix_keeps_it():
    from dataclasses import replace

    full = PRESETS["full"]
    rates = [learning_rate(full, e) for e in range(full.epochs)]
    assert rates[0] == full.learning_rate and all(np.diff(rates) < 0)
    assert rates[full.epochs // 2] == pytest.approx(full.learning_rate / 2)
    assert 0 < rates[-1] < 0.01 * full.learning_rate
    appendix = replace(full, decay="none")
    assert {learning_rate(appendix, e) for e in range(full.epochs)} == {3e-4}
    with pytest.raises(ValueError, match="decay"):
        replace(full, decay="linear")


def test_the_distance_loss_predicts_the_likelier_outcome_and_the_mse_the_mean():
    """Of four objects one is pushed 1 unit, three stay: the MSE is least for a quarter unit of
    motion given to all, the distance loss for none (the rollout error's own choice)."""
    from dataclasses import replace

    model = PropNetDynamics()               # unit motion statistics: errors in metres
    true = torch.zeros(4, 1, 7)
    true[..., 6] = 1.0
    true[0, 0, 0] = 1.0
    moves = torch.linspace(0.0, 1.0, 21)
    pred = true[None].repeat(21, 1, 1, 1)
    pred[..., 0] = moves[:, None, None]
    for loss, best in (("mse", 0.25), ("distance", 0.0)):
        values = [float(step_loss(model, p, true, loss)) for p in pred]
        assert float(moves[int(np.argmin(values))]) == pytest.approx(best), (loss, values)
    assert PRESETS["full"].loss == "distance" and PRESETS["random_walk"].loss == "mse"
    with pytest.raises(ValueError, match="loss"):
        replace(PRESETS["full"], loss="l1")


def test_model_files_round_trip_and_refuse_damage(tmp_path):
    model = PropNetDynamics(DynamicsConfig(hidden=16))
    model.set_normalisation(torch.rand(16), torch.rand(16) + 0.5, torch.rand(6), torch.rand(6))
    path = tmp_path / "m.pt"
    model.save(path, {"note": 1})
    again = PropNetDynamics.load(path)
    poses, pusher, lo, hi = scene([[0.0, 0.0]], [-0.06, 0.0])
    a = torch.tensor([[0.2, 0.0]])
    assert torch.equal(model.step(poses, pusher, a, lo, hi)[0], again.step(poses, pusher, a,
                                                                           lo, hi)[0])
    assert again.report == {"note": 1}
    path.write_bytes(b"not a model")
    with pytest.raises(DynamicsFileError, match="corrupt"):
        PropNetDynamics.load(path)
    with pytest.raises(DynamicsFileError, match="does not exist"):
        PropNetDynamics.load(tmp_path / "missing.pt")


def test_invariant_inputs_move_every_object_alike_wherever_the_scene_lies_and_faces():
    # The same scene turned by 0.7 rad and moved on the table: an invariant model (untrained
    # weights: nothing learned) predicts the same motions, turned and moved with it.
    gen = torch.Generator().manual_seed(0)
    b, n = 64, 3
    poses = torch.zeros(b, n, 7)
    poses[..., :2] = torch.rand(b, n, 2, generator=gen) * 0.1 - 0.05
    poses[..., 2] = 0.05
    yaw = torch.rand(b, n, generator=gen) * 2 * np.pi
    poses[..., 5], poses[..., 6] = torch.sin(yaw / 2), torch.cos(yaw / 2)
    pusher = torch.zeros(b, 3)
    pusher[:, :2] = torch.rand(b, 2, generator=gen) * 0.1 - 0.05
    hi = torch.rand(b, n, 3, generator=gen) * 0.03 + 0.02
    action = torch.rand(b, 2, generator=gen) * 0.6 - 0.3
    turn = torch.tensor(Rotation.from_euler("z", 0.7).as_matrix()[:2, :2], dtype=torch.float32)
    shift = torch.tensor([0.05, -0.02])
    moved = poses.clone()
    moved[..., :2] = poses[..., :2] @ turn.T + shift
    moved[..., 3:] = quat_multiply(torch.tensor(Rotation.from_euler("z", 0.7).as_quat(),
                                                dtype=torch.float32).expand(b, n, 4),
                                   poses[..., 3:])
    pusher_moved = torch.cat([pusher[:, :2] @ turn.T + shift, pusher[:, 2:]], 1)
    for invariant, inputs in ((True, 14), (False, 16)):
        torch.manual_seed(1)
        model = PropNetDynamics(DynamicsConfig(invariant=invariant, skip_unreached=False))
        model.set_normalisation(torch.rand(inputs), torch.rand(inputs) + 0.5, torch.zeros(6),
                                torch.full((6,), 0.01))
        with torch.no_grad():
            before = model.step(poses, pusher, action, -hi, hi)[0]
            after = model.step(moved, pusher_moved, action @ turn.T, -hi, hi)[0]
        gap = float((before[..., :2] @ turn.T + shift - after[..., :2]).abs().max())
        motion = float((before[..., :2] - poses[..., :2]).abs().max())
        assert motion > 1e-4
        assert (gap < 1e-6) if invariant else (gap > 0.1 * motion)


def test_a_model_file_from_before_the_invariant_inputs_loads_with_the_table_frames(tmp_path):
    path = tmp_path / "old.pt"
    old = PropNetDynamics(DynamicsConfig(hidden=16))
    old.save(path)
    doc = torch.load(path, weights_only=True)
    del doc["config"]["invariant"]
    torch.save(doc, path)
    again = PropNetDynamics.load(path)
    assert not again.config.invariant
    poses, pusher, lo, hi = scene([[0.0, 0.0]], [-0.06, 0.0])
    a = torch.tensor([[0.2, 0.0]])
    assert torch.equal(old.step(poses, pusher, a, lo, hi)[0],
                       again.step(poses, pusher, a, lo, hi)[0])


def test_noise_has_the_configured_variance_and_correlation():
    g = torch.Generator().manual_seed(0)
    noise = correlated_noise(4000, 30, 2, 0.04, 0.5, g)
    assert float(noise.var()) == pytest.approx(0.04, rel=0.05)
    a, b = noise[:, 1:].reshape(-1), noise[:, :-1].reshape(-1)
    assert float(torch.corrcoef(torch.stack([a, b]))[0, 1]) == pytest.approx(0.5, abs=0.03)
    assert samples_for(3) == 800 and samples_for(2) == samples_for(4) == 400


# Arrived, it hovers within the sampling noise: one step of sigma = 0.2 m/s is 4 cm, which the
# range-scaled weights average down more (they also move it to the goal more slowly).
@pytest.mark.parametrize("cost_scale, hover", [("median", 0.06), ("range", 0.04)])
def test_mppi_drives_a_point_mass_to_its_goal(cost_scale, hover):
    goal, dt = torch.tensor([0.25, -0.15]), 0.2
    mppi = MPPI(MPPIConfig(horizon=15, samples=300, cost_scale=cost_scale), seed=1)
    x = torch.tensor([-0.1, 0.1])
    dists = []
    for _ in range(25):
        def cost(actions, x=x):
            path = x + torch.cumsum(actions, 1) * dt
            dist = torch.linalg.norm(path - goal, dim=-1)
            return dist.mean(1) + dist[:, -1]
        plan = mppi.plan(cost)
        assert plan.abs().max() <= 0.3
        x = x + plan[0] * dt
        mppi.shift()
        dists.append(float(torch.linalg.norm(x - goal)))
    assert min(dists) < 0.015 and max(dists[-8:]) < hover, dists   # from 0.42 m away


def test_median_scaled_weights_follow_the_best_samples_whatever_the_worst_do():
    # One good plan, 700 middling ones, 99 disasters (a push that throws an object away).
    costs = torch.cat([torch.zeros(1), torch.full((700,), 0.3), torch.full((99,), 10.0)])
    by_range = MPPI(MPPIConfig(cost_scale="range")).weights(costs)
    by_median = MPPI(MPPIConfig(cost_scale="median")).weights(costs)
    assert float(by_range[0]) < 0.01       # the middling ones carry the mean
    assert float(by_median[0]) > 0.9       # the good one does
    for w in (by_range, by_median):
        # float32 over 800 weights: the sum's rounding depends on the CPU's vector width
        # (0.9999983 on an AMD EPYC), so 1e-5, not pytest's default 1e-6.
        assert float(w.sum()) == pytest.approx(1.0, abs=1e-5) and float(w[-99:].sum()) < 0.01
    with pytest.raises(ValueError, match="cost_scale"):
        MPPIConfig(cost_scale="mean")
    with pytest.raises(ValueError, match="iterations >= 1"):
        MPPIConfig(iterations=0)


def test_goal_cost_prefers_reaching_the_goal():
    goal = torch.tensor([[0.1, 0.0, 0.04, 0, 0, 0, 1.0]])
    near = goal.expand(1, 3, 1, 7).clone()
    far = near.clone()
    far[..., 0] += 0.1
    costs = goal_cost(torch.cat([near, far]), goal, CostConfig())
    assert costs[0] == 0 and costs[1] == pytest.approx(0.2)


def test_the_approach_term_rewards_getting_to_the_spot_and_never_taxes_the_push():
    """One object 5 cm from its goal along +x, the push spot 4 cm behind it. Hovering at the
    spot and pushing from contact (nearer the object than the spot, the object moving on)
    cost the same approach; arriving later costs more."""
    goal = torch.tensor([[0.05, 0.0, 0.04, 0, 0, 0, 1.0]])
    target = PushTarget(0, torch.tensor([1.0, 0.0]), 0.04)
    steps = 5
    still = torch.tensor([0.0, 0.0, 0.04, 0, 0, 0, 1.0]).expand(1, steps, 1, 7).clone()
    pushed = still.clone()
    pushed[0, :, 0, 0] = torch.linspace(0.0, 0.05, steps)
    hover = torch.tensor([-0.04, 0.0, 0.0]).expand(1, steps, 3).clone()
    push = hover.clone()       # at the spot, then in contact: 1.5 cm nearer than the spot
    push[0, 1:, 0] = pushed[0, 1:, 0, 0] - 0.025
    late = hover.clone()
    late[0, :2, 0] = -0.1                                 # 6 cm off for two steps, then there
    config, none = CostConfig(approach_weight=0.3), CostConfig(approach_weight=0.0)

    def approach(poses, path):
        return float(goal_cost(poses, goal, config, path, target)
                     - goal_cost(poses, goal, none, path, target))

    assert approach(still, hover) == pytest.approx(0.0, abs=1e-7)
    assert approach(pushed, push) == pytest.approx(0.0, abs=1e-7)
    assert approach(still, late) == pytest.approx(0.3 * 0.06 * 2 / steps, rel=1e-5)
    assert goal_cost(pushed, goal, config, push, target) < goal_cost(still, goal, config, hover,
                                                                     target)


def final_over_initial(model, task, seeds, mppi: MPPIConfig, actions: int) -> list[float]:
    """Per seed of ``task``, the planner's final over initial error on ground truth, looking
    ahead as the node does."""
    ratios = []
    with World() as world:
        for seed in seeds:
            goal = task(world, seed)
            result = run_trial(world, PushPlanner(model, mppi, seed=0), goal, actions,
                               look_ahead=True)
            ratios.append(result.final_error / result.initial_error)
    return ratios


# Rig seeds (the bridge's reset seeds) of the short-push tasks below.
SHORT_PUSH_SEEDS = (0, 1, 2, 3, 4, 5)


def test_short_pushes_move_the_nearest_object_just_so_far(shipped_dynamics):
    """The last stretch of every task: the object nearest the pusher 4 cm further on in 8
    actions, with the graph test's MPPI (400 samples x 15), judged on the simulator. Measured
    on an AMD EPYC: mean final over initial error 0.24, the worst seed 0.45; with the approach
    term on the pusher's distance itself, which taxed pushing from contact, 0.51 and 0.78
    (plans hovered at the spot). A planner that commands zero keeps 1.0."""
    ratios = final_over_initial(shipped_dynamics[0], short_push_task, SHORT_PUSH_SEEDS,
                                MPPIConfig(horizon=15, samples=400, scene_samples=400),
                                SHORT_PUSH_ACTIONS)
    print("short pushes, final over initial error:", dict(zip(SHORT_PUSH_SEEDS, ratios,
                                                              strict=True)))
    assert np.mean(ratios) < 0.4 and max(ratios) < 0.9, ratios


def test_briefly_trained_dynamics_beat_not_moving_on_held_out_rollouts(trained_dynamics):
    model, report, cache, preset = trained_dynamics
    assert report["rollout_pos_err_mm"] < report["no_motion_pos_err_mm"], report
    # The saved file is the best epoch: evaluating it again gives its validation figures.
    from osf_planner.propnet.dataset import load_trajectories, split
    from osf_planner.propnet.model import model_path
    from osf_planner.propnet.training import data_dir
    _, val = split(load_trajectories(data_dir(cache, preset, 0)), 0.1, 0)
    saved, windows = PropNetDynamics.load(model_path(cache, preset.name)), val.windows(3)
    again = evaluate(saved, windows)
    assert again["rollout_pos_err_mm"] == pytest.approx(report["rollout_pos_err_mm"], rel=1e-4)
    # The per-object errors behind that mean, in small batches, are each object's own.
    err, still = final_errors(saved, windows, batch=7)
    with torch.no_grad():
        poses, _ = saved.rollout(windows.poses[:, 0], windows.pusher[:, 0], windows.actions,
                                 windows.bbox_min, windows.bbox_max)
    final = windows.poses[:, -1, :, :3]
    assert torch.allclose(err, torch.linalg.norm(poses[:, -1, :, :3] - final, dim=-1), atol=1e-6)
    assert torch.equal(still, torch.linalg.norm(windows.poses[:, 0, :, :3] - final, dim=-1))


def test_training_sets_each_epochs_rate_from_the_schedule(tmp_path):
    from dataclasses import replace

    from osf_planner.propnet.training import fit
    from osf_sim_bridge.datagen import PushDataConfig, generate_push_data

    preset = replace(PRESETS["quick"], trajectories=20, epochs=3, decay="cosine")
    generate_push_data(tmp_path / "data", PushDataConfig(
        preset.trajectories, preset.steps, seed=0, world=preset.world, scene=preset.scene),
        progress=False)
    fit(preset, tmp_path / "data", tmp_path / "model.pt", progress=False)
    state = torch.load(tmp_path / "model.checkpoint.pt", map_location="cpu", weights_only=False)
    last = state["optimiser"]["param_groups"][0]["lr"]
    assert last == pytest.approx(learning_rate(preset, preset.epochs - 1)) == 7.5e-5


def test_planner_acts_within_bounds_and_refuses_bad_scenes(shipped_dynamics):
    model, _ = shipped_dynamics
    with World() as world:
        goal = sample_task(world, seed=4)
        planner = PushPlanner(model, MPPIConfig(horizon=8, samples=64, iterations=2), seed=0)
        result = run_trial(world, planner, goal, actions=3)
    assert result.errors.shape == (4, 3) and result.actions.shape == (3, 2)
    assert np.all(np.abs(result.actions) <= 0.3 + 1e-9) and np.all(np.isfinite(result.actions))
    lo, hi = np.zeros((3, 3)), np.ones((3, 3))
    bad = goal.copy()
    bad[1, 0] = np.nan
    with pytest.raises(PlanningError, match="object poses: NaN"):
        planner.act(bad, np.zeros(3), lo, hi)
    with pytest.raises(PlanningError, match="shape"):
        planner.act(goal[:2], np.zeros(3), lo, hi)


def test_open_loop_plans_a_whole_bounded_sequence_towards_the_goal(shipped_dynamics):
    model, _ = shipped_dynamics
    poses, pusher, lo, hi = scene([[0.0, 0.0]], [-0.09, 0.0])
    goal = poses[0].clone()
    goal[0, 0] += 0.06
    planner = PushPlanner(model, MPPIConfig(horizon=12, samples=128), seed=0)
    planner.set_goal(goal.numpy())
    plan = planner.plan_sequence(poses[0].numpy(), pusher[0].numpy(), lo[0].numpy(),
                                 hi[0].numpy(), iterations=4)
    assert plan.shape == (12, 2) and np.all(np.abs(plan) <= 0.3) and np.all(np.isfinite(plan))
    with torch.no_grad():
        predicted, _ = model.rollout(poses, pusher,
                                     torch.as_tensor(plan, dtype=torch.float32)[None], lo, hi)
    still = float(torch.linalg.norm(poses[0, 0, :2] - goal[0, :2]))
    moved = float(torch.linalg.norm(predicted[0, -1, 0, :2] - goal[0, :2]))
    assert moved < still, (moved, still)
    with pytest.raises(ValueError, match="at least 1 iteration"):
        planner.plan_sequence(poses[0].numpy(), pusher[0].numpy(), lo[0].numpy(),
                              hi[0].numpy(), iterations=0)


def test_looking_ahead_makes_the_first_update_from_the_predicted_scene(shipped_dynamics):
    """After an action the planner makes one of the next replan's two updates from the scene
    the dynamics predict (the box pushed, the pusher moved by the action), and the replan on
    the scene itself then makes only the one left, with ``scene_samples`` samples; without
    looking ahead it makes both with all the samples."""
    model, _ = shipped_dynamics
    poses, pusher, lo, hi = (t[0].numpy() for t in scene([[0.0, 0.0]], [-0.065, 0.0]))
    goal = poses.copy()
    goal[0, 0] += 0.08
    planner = PushPlanner(model, MPPIConfig(horizon=6, samples=32, iterations=2,
                                            scene_samples=8), seed=0)
    planner.set_goal(goal)
    planner.mppi.mean[:, 0] = 0.25                  # a plan that pushes the box goalwards
    starts = []
    improve = planner.improve
    planner.improve = lambda *scene_, **kw: starts.append(scene_) or improve(*scene_, **kw)
    assert not planner.look_ahead()                 # nothing to look ahead from yet
    action = planner.act(poses, pusher, lo, hi)
    assert len(starts) == 2 and len(planner.mppi.last_costs) == 32
    assert planner.look_ahead() and not planner.look_ahead()   # one update, not the last
    with torch.no_grad():
        expected, tip = model.step(*(torch.as_tensor(a, dtype=torch.float32)[None] for a in (
            poses, pusher, action, lo, hi)))
    moved, moved_tip = starts[2][0], starts[2][1]
    assert moved[0, 0] > poses[0, 0] + 0.005, "the predicted box was not pushed"
    np.testing.assert_allclose(moved, expected[0].numpy(), atol=1e-6)
    np.testing.assert_allclose(moved_tip, tip[0].numpy(), atol=1e-6)
    planner.act(moved, moved_tip, lo, hi)
    assert len(starts) == 4 and starts[3][0] is moved     # only the update left
    assert len(planner.mppi.last_costs) == 8
    planner.act(moved, moved_tip, lo, hi)
    assert len(starts) == 6                               # no look-ahead: both updates
    assert len(planner.mppi.last_costs) == 32
    with pytest.raises(ValueError, match="scene_samples"):
        MPPIConfig(scene_samples=1)


def test_a_scene_that_comes_cuts_the_look_ahead_short(shipped_dynamics):
    """The look-ahead rolls its sequences out ``ahead_chunk`` at a time and asks between chunks
    whether the scene has come: the update is then made from those rolled out, so the scene
    waits for one chunk, not for all of them, and the scene's update rolls out the rest if
    that is more than its own. Never asked to stop, it is the update it was."""
    model, _ = shipped_dynamics
    poses, pusher, lo, hi = (t[0].numpy() for t in scene([[0.0, 0.0]], [-0.065, 0.0]))
    goal = poses.copy()
    goal[0, 0] += 0.08
    config = MPPIConfig(horizon=6, samples=32, iterations=2, scene_samples=8, ahead_chunk=8)

    def looked_ahead(stop):
        planner = PushPlanner(model, config, seed=0)
        planner.set_goal(goal)
        planner.act(poses, pusher, lo, hi)
        assert planner.look_ahead(stop)
        return planner

    asked = []
    cut = looked_ahead(lambda: asked.append(1) or len(asked) >= 2)   # came after 2 chunks
    assert len(cut.mppi.last_costs) == cut.ahead_samples == 16 and len(asked) == 2
    whole = looked_ahead(lambda: False)
    assert len(whole.mppi.last_costs) == whole.ahead_samples == 32
    unasked = PushPlanner(model, config, seed=0)
    unasked.set_goal(goal)
    unasked.act(poses, pusher, lo, hi)
    assert unasked.look_ahead()
    torch.testing.assert_close(whole.plan, unasked.plan)
    assert not torch.equal(cut.plan, whole.plan)
    # The scene's update makes up the samples a cut look-ahead left: 32 - 16, not 8.
    for planner, from_scene in ((cut, 16), (whole, 8)):
        planner.act(poses, pusher, lo, hi)
        assert len(planner.mppi.last_costs) == from_scene
    with pytest.raises(ValueError, match="ahead_chunk"):
        MPPIConfig(ahead_chunk=1)


# The task seeds among 0-9 whose start is within 0.15 m of its goal (0.143, 0.125, 0.149 m; the
# others 0.17-0.27 m): 30 actions cannot be asked to undo a larger scramble.
TRUTH_SEEDS = (4, 6, 9)


def test_closed_loop_on_ground_truth_brings_the_objects_to_their_goal(shipped_dynamics):
    """The whole planner (the shipped dynamics inside MPPI, replanning every action, looking ahead
    while the world executes and then updating from the scene with half the samples, as the
    node does) judged on the simulator, not on its own model: final over initial mean error
    below 0.6 on average over the seeds and below 0.5 in most of them (measured on an AMD
    EPYC: 0.15, 0.15 and 0.08; 0.35, 0.66 and 0.34 before the approach term stopped taxing
    pushes from contact). A planner that commands zero keeps 1.0 in
    every seed. The shipped model, not this session's quick one: the bits of a trained model
    differ across CPUs, and the quick model's figures with them (0.19 / 0.24 / 0.91 on one
    machine, 0.69 / 0.38 / 1.13 on another)."""
    ratios = final_over_initial(shipped_dynamics[0], sample_task, TRUTH_SEEDS,
                                MPPIConfig(horizon=20, samples=400, scene_samples=200), 30)
    print("final over initial error, per seed:", dict(zip(TRUTH_SEEDS, ratios, strict=True)))
    assert np.mean(ratios) < 0.6 and np.median(ratios) < 0.5, ratios


def test_continuous_plans_start_from_the_state_the_prior_actions_lead_to(shipped_dynamics):
    """``plan_after`` plans from the scene the dynamics predict after the actions that run
    before the plan starts (the pushed box, the moved pusher), and rolls the last plan on by
    the actions that ran."""
    model, _ = shipped_dynamics
    poses, pusher, lo, hi = (t[0].numpy() for t in scene([[0.0, 0.0]], [-0.065, 0.0]))
    goal = poses.copy()
    goal[0, 0] += 0.08
    planner = PushPlanner(model, MPPIConfig(horizon=6, samples=32, iterations=1), seed=0)
    planner.set_goal(goal)
    planner.mppi.mean[:, 0] = torch.arange(6, dtype=torch.float32) / 100   # a known plan
    starts = []
    improve = planner.improve
    planner.improve = lambda *scene_, **kw: starts.append(scene_) or improve(*scene_, **kw)
    prior = np.array([[0.25, 0.0], [0.125, 0.0]])     # a push, then half an action's worth
    shifted = planner.mppi.mean[2:].clone()
    planner.mppi.plan = lambda cost, *a, **kw: (seen.append(planner.mppi.mean.clone()),
                                                planner.mppi.mean.clone())[1]
    seen = []
    plan = planner.plan_after(poses, pusher, lo, hi, prior, shift=2)
    with torch.no_grad():
        p, tip = (torch.as_tensor(a, dtype=torch.float32)[None] for a in (poses, pusher))
        box, bounds = (torch.as_tensor(a, dtype=torch.float32)[None] for a in (lo, hi))
        for a in prior:
            p, tip = model.step(p, tip, torch.as_tensor(a, dtype=torch.float32)[None], box, bounds)
    assert starts[0][0][0, 0] > poses[0, 0] + 0.005, "the predicted box was not pushed"
    np.testing.assert_allclose(starts[0][0], p[0].numpy(), atol=1e-6)
    np.testing.assert_allclose(starts[0][1], tip[0].numpy(), atol=1e-6)
    np.testing.assert_allclose(seen[0][:4], shifted, atol=1e-7)   # rolled on by two actions
    assert plan.shape == (6, 2)
