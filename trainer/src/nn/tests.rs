//! Tests across the engine: gradient checks of every backward pass against central
//! finite differences of an independent f64 reference (naive loops, no GEMM), the
//! networks' GEMM forward against that reference, Adam against hand-computed values,
//! soft updates, initialisation bounds, determinism, checkpoints and an overfit run.
//!
//! Gradient-check tolerances: the loss is re-evaluated in f64 from the f32 parameters
//! (cast exactly), so central differences with `ε = 1e-6` have truncation error
//! ~ε²·|f'''| ≈ 1e-12 and rounding error ~1e-16/ε = 1e-10; what remains is the f32
//! analytic gradient's own rounding. The bound is `|g − g_fd| ≤ 1e-3·|g_fd| + 1e-6`.
//! ReLU kinks: the small-network checks assert that no ReLU pre-activation at the base
//! point is within `1e-4` of zero, which a perturbation of `ε = 1e-6` (on inputs of
//! order 1) cannot cross; the paper-sized check, where some unit always sits near zero,
//! skips a sample whose `±ε` evaluations switch any ReLU on or off.

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

use super::*;

const FD_EPS: f64 = 1e-6;
const KINK_MARGIN: f64 = 1e-4;

fn assert_grad_close(analytic: f32, numeric: f64, what: &str) {
    let err = (f64::from(analytic) - numeric).abs();
    assert!(
        err <= 1e-3 * numeric.abs() + 1e-6,
        "{what}: analytic {analytic:e} vs finite difference {numeric:e}"
    );
}

fn random_vec(rng: &mut impl Rng, len: usize, bound: f32) -> Vec<f32> {
    (0..len).map(|_| rng.random_range(-bound..bound)).collect()
}

fn flat(params: &impl ParamView) -> Vec<f64> {
    params
        .params()
        .flat_map(|(_, p)| p.iter().map(|&x| f64::from(x)))
        .collect()
}

// ---------- f64 reference implementation (naive loops) ----------

/// Layer shapes `(in, out)` in flat-view order; a flat vector holds `w, b` per layer.
fn shapes(layers: &[Dense; 3]) -> [(usize, usize); 3] {
    layers.each_ref().map(|l| (l.in_dim(), l.out_dim()))
}

/// `y = x·Wᵀ + b` on a batch, with the pre-activation minimum `|z|` tracked.
fn ref_dense(theta: &[f64], at: &mut usize, (n_in, n_out): (usize, usize), x: &[f64]) -> Vec<f64> {
    let w = &theta[*at..*at + n_in * n_out];
    let b = &theta[*at + n_in * n_out..*at + n_in * n_out + n_out];
    *at += n_in * n_out + n_out;
    let batch = x.len() / n_in;
    let mut y = vec![0.0; batch * n_out];
    for j in 0..batch {
        for o in 0..n_out {
            y[j * n_out + o] = b[o]
                + (0..n_in)
                    .map(|i| w[o * n_in + i] * x[j * n_in + i])
                    .sum::<f64>();
        }
    }
    y
}

/// What the reference's ReLUs saw: the smallest |pre-activation| and the on/off pattern.
struct Trace {
    min_abs: f64,
    mask: Vec<bool>,
}

impl Trace {
    fn new() -> Self {
        Self {
            min_abs: f64::INFINITY,
            mask: Vec::new(),
        }
    }
}

fn ref_relu(z: &mut [f64], trace: &mut Trace) {
    for v in z {
        trace.min_abs = trace.min_abs.min(v.abs());
        trace.mask.push(*v > 0.0);
        *v = v.max(0.0);
    }
}

/// Training-mode batch normalisation of row-major `x` (`batch × dim`), its `γ, β` (and
/// the unused running statistics) read from `theta` at `at`; nothing without `normed`.
fn ref_norm(theta: &[f64], at: &mut usize, dim: usize, x: &mut [f64], normed: bool) {
    if !normed {
        return;
    }
    let (gamma, beta) = (&theta[*at..*at + dim], &theta[*at + dim..*at + 2 * dim]);
    *at += 4 * dim;
    let batch = x.len() / dim;
    for f in 0..dim {
        let mean = (0..batch).map(|j| x[j * dim + f]).sum::<f64>() / batch as f64;
        let var = (0..batch)
            .map(|j| (x[j * dim + f] - mean).powi(2))
            .sum::<f64>()
            / batch as f64;
        for j in 0..batch {
            let x_hat = (x[j * dim + f] - mean) / (var + norm::EPSILON).sqrt();
            x[j * dim + f] = gamma[f] * x_hat + beta[f];
        }
    }
}

/// Where the normalisation parameters start in a flat vector: after the dense layers.
fn norms_at(s: &[(usize, usize); 3]) -> usize {
    s.iter().map(|(i, o)| i * o + o).sum()
}

fn ref_actor(theta: &[f64], actor: &Actor, obs: &[f64], trace: &mut Trace) -> Vec<f64> {
    let s = shapes(actor.layers());
    let normed = !actor.norms().is_empty();
    let (mut at, mut at_n) = (0, norms_at(&s));
    let mut x = obs.to_vec();
    ref_norm(theta, &mut at_n, s[0].0, &mut x, normed);
    let mut h = ref_dense(theta, &mut at, s[0], &x);
    ref_norm(theta, &mut at_n, s[0].1, &mut h, normed);
    ref_relu(&mut h, trace);
    let mut h = ref_dense(theta, &mut at, s[1], &h);
    ref_norm(theta, &mut at_n, s[1].1, &mut h, normed);
    ref_relu(&mut h, trace);
    let z = ref_dense(theta, &mut at, s[2], &h);
    let map = actor.output_map();
    let d = map.dim();
    z.iter()
        .enumerate()
        .map(|(i, z)| f64::from(map.offset[i % d]) + f64::from(map.scale[i % d]) * z.tanh())
        .collect()
}

fn ref_critic(
    theta: &[f64],
    critic: &Critic,
    obs: &[f64],
    action: &[f64],
    trace: &mut Trace,
) -> Vec<f64> {
    let s = shapes(critic.layers());
    let (h1, act_dim) = (critic.hidden().h1, critic.act_dim());
    let normed = !critic.norms().is_empty();
    let (mut at, mut at_n) = (0, norms_at(&s));
    let mut x = obs.to_vec();
    ref_norm(theta, &mut at_n, s[0].0, &mut x, normed);
    let mut h = ref_dense(theta, &mut at, s[0], &x);
    ref_norm(theta, &mut at_n, s[0].1, &mut h, normed);
    ref_relu(&mut h, trace);
    let x2: Vec<f64> = h
        .chunks_exact(h1)
        .zip(action.chunks_exact(act_dim))
        .flat_map(|(h, a)| h.iter().chain(a).copied())
        .collect();
    let mut h = ref_dense(theta, &mut at, s[1], &x2);
    ref_relu(&mut h, trace);
    ref_dense(theta, &mut at, s[2], &h)
}

fn ref_td_loss(theta: &[f64], critic: &Critic, b: &TdBatch<'_>, trace: &mut Trace) -> f64 {
    let obs: Vec<f64> = b.obs.iter().map(|&x| x.into()).collect();
    let act: Vec<f64> = b.action.iter().map(|&x| x.into()).collect();
    let q = ref_critic(theta, critic, &obs, &act, trace);
    let k = q.len();
    (0..k)
        .map(|j| {
            let w = b.is_weights.map_or(1.0, |w| f64::from(w[j]));
            let d = q[j] - f64::from(b.target_q[j]);
            w * d * d
        })
        .sum::<f64>()
        / k as f64
}

fn to_f64(x: &[f32]) -> Vec<f64> {
    x.iter().map(|&v| v.into()).collect()
}

// ---------- fixtures ----------

fn small_actor(rng: &mut impl Rng) -> Actor {
    let spec = ActorSpec {
        obs_dim: 3,
        hidden: HiddenSizes { h1: 5, h2: 4 },
        action_low: vec![-2.0, 0.0],
        action_high: vec![2.0, 1.0],
    };
    let mut actor = Actor::new(&spec, rng);
    // Lillicrap's ±3e-3 output layer leaves tanh nearly linear; widen it so the check
    // exercises tanh's curvature.
    let l3 = &mut actor.layers_mut()[2];
    for w in l3.weight_mut() {
        *w = rng.random_range(-1.0..1.0);
    }
    actor
}

fn small_critic(rng: &mut impl Rng, obs_dim: usize, act_dim: usize) -> Critic {
    let spec = CriticSpec {
        obs_dim,
        act_dim,
        hidden: HiddenSizes { h1: 5, h2: 4 },
    };
    let mut critic = Critic::new(&spec, rng);
    for w in critic.layers_mut()[2].weight_mut() {
        *w = rng.random_range(-1.0..1.0);
    }
    critic
}

// ---------- dense layer ----------

/// `L = Σ c ⊙ Y` for a fixed random `c`, so `dL/dY = c`; every entry of dW, db and dX is
/// checked against central differences of the f64 reference.
#[test]
fn dense_backward_matches_finite_differences() {
    let mut rng = Pcg64Mcg::seed_from_u64(1);
    let layer = Dense::fan_in(4, 3, &mut rng);
    let batch = 5;
    let x = random_vec(&mut rng, batch * 4, 1.0);
    let c = random_vec(&mut rng, batch * 3, 1.0);
    let mut grad = layer.zero_grad();
    let mut dx = vec![0.0; x.len()];
    layer.backward(&x, &c, &mut grad, Some(&mut dx));

    let loss = |theta: &[f64], x: &[f64]| -> f64 {
        let y = ref_dense(theta, &mut 0, (4, 3), x);
        y.iter().zip(&c).map(|(y, c)| y * f64::from(*c)).sum()
    };
    let theta = flat(&layer);
    let x64 = to_f64(&x);
    let analytic: Vec<f32> = grad.params().flat_map(|(_, g)| g.iter().copied()).collect();
    for i in 0..theta.len() {
        let (mut p, mut m) = (theta.clone(), theta.clone());
        p[i] += FD_EPS;
        m[i] -= FD_EPS;
        let n = (loss(&p, &x64) - loss(&m, &x64)) / (2.0 * FD_EPS);
        assert_grad_close(analytic[i], n, &format!("dense param {i}"));
    }
    for i in 0..x.len() {
        let (mut p, mut m) = (x64.clone(), x64.clone());
        p[i] += FD_EPS;
        m[i] -= FD_EPS;
        let n = (loss(&theta, &p) - loss(&theta, &m)) / (2.0 * FD_EPS);
        assert_grad_close(dx[i], n, &format!("dense input {i}"));
    }
}

#[test]
fn dense_forward_matches_naive_reference() {
    let mut rng = Pcg64Mcg::seed_from_u64(2);
    for &(n_in, n_out, batch) in &[(4, 400, 32), (401, 300, 64), (300, 1, 32), (3, 5, 1)] {
        let layer = Dense::fan_in(n_in, n_out, &mut rng);
        let x = random_vec(&mut rng, batch * n_in, 1.0);
        let mut y = vec![0.0; batch * n_out];
        layer.forward(&x, &mut y);
        let want = ref_dense(&flat(&layer), &mut 0, (n_in, n_out), &to_f64(&x));
        // |x|, |w| < 1 and |b| ≤ 1/√in: the sum of |terms| is < 1 + √in, f32 rounding
        // of an n_in-term sum stays well under 1e-5·(1 + √in).
        let tol = 1e-5 * (1.0 + (n_in as f64).sqrt());
        for (g, w) in y.iter().zip(&want) {
            assert!(
                (f64::from(*g) - w).abs() <= tol,
                "{n_in}→{n_out}: {g} vs {w}"
            );
        }
    }
}

// ---------- networks ----------

#[test]
fn network_forwards_match_naive_reference() {
    let mut rng = Pcg64Mcg::seed_from_u64(3);
    let actor = Actor::new(
        &ActorSpec {
            obs_dim: 4,
            hidden: HiddenSizes::PAPER,
            action_low: vec![-3.0],
            action_high: vec![3.0],
        },
        &mut rng,
    );
    let critic = Critic::new(
        &CriticSpec {
            obs_dim: 4,
            act_dim: 1,
            hidden: HiddenSizes::PAPER,
        },
        &mut rng,
    );
    let obs = random_vec(&mut rng, 32 * 4, 2.0);
    let mut ws = Workspace::new();
    let a = actor.forward(&obs, &mut ws.actor).to_vec();
    let q = critic.forward(&obs, &a, &mut ws.critic).to_vec();
    let mut sink = Trace::new();
    let a_ref = ref_actor(&flat(&actor), &actor, &to_f64(&obs), &mut sink);
    let q_ref = ref_critic(
        &flat(&critic),
        &critic,
        &to_f64(&obs),
        &to_f64(&a),
        &mut sink,
    );
    for (g, w) in a.iter().zip(&a_ref) {
        assert!((f64::from(*g) - w).abs() <= 1e-5, "actor {g} vs {w}");
    }
    for (g, w) in q.iter().zip(&q_ref) {
        assert!((f64::from(*g) - w).abs() <= 1e-5, "critic {g} vs {w}");
    }
}

fn td_batch_data(rng: &mut impl Rng, k: usize, obs_dim: usize, act_dim: usize) -> [Vec<f32>; 4] {
    [
        random_vec(rng, k * obs_dim, 1.5),
        random_vec(rng, k * act_dim, 1.0),
        random_vec(rng, k, 1.0),
        (0..k).map(|_| rng.random_range(0.1..1.0)).collect(),
    ]
}

/// `γ, β` of every normalisation away from the identity, so the checks see them act.
fn randomise_norms(net: &mut impl ParamViewMut, rng: &mut impl Rng) {
    for (kind, p) in net.params_mut() {
        if kind == ParamKind::Norm {
            for v in p {
                *v += rng.random_range(-0.5..0.5);
            }
        }
    }
}

/// Every critic parameter of a 3-5-4 critic (2-d action), weighted loss with IS weights.
#[test]
fn critic_td_loss_gradient_matches_finite_differences() {
    critic_td_loss_gradient_check(4, false);
}

/// The same with batch normalisation on the state input and the first hidden layer.
#[test]
fn normalised_critic_td_loss_gradient_matches_finite_differences() {
    critic_td_loss_gradient_check(4, true);
}

fn critic_td_loss_gradient_check(seed: u64, normed: bool) {
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let mut critic = small_critic(&mut rng, 3, 2);
    if normed {
        critic = critic.with_batch_norm();
        randomise_norms(&mut critic, &mut rng);
    }
    let [obs, action, target_q, w] = td_batch_data(&mut rng, 6, 3, 2);
    let batch = TdBatch {
        obs: &obs,
        action: &action,
        target_q: &target_q,
        is_weights: Some(&w),
    };
    let mut ws = CriticWorkspace::new();
    let mut grad = critic.zero_grad();
    let loss = critic.td_loss_backward(&batch, &mut ws, &mut grad);

    let theta = flat(&critic);
    let mut trace = Trace::new();
    let loss_ref = ref_td_loss(&theta, &critic, &batch, &mut trace);
    assert!(
        trace.min_abs > KINK_MARGIN,
        "a ReLU pre-activation is {:e} from the kink",
        trace.min_abs
    );
    assert!((f64::from(loss) - loss_ref).abs() <= 1e-5 * loss_ref.abs().max(1.0));
    // δ_j = Q − y, per sample.
    let q_ref = ref_critic(&theta, &critic, &to_f64(&obs), &to_f64(&action), &mut trace);
    for ((d, q), y) in ws.td_error().iter().zip(&q_ref).zip(&target_q) {
        assert!((f64::from(*d) - (q - f64::from(*y))).abs() < 1e-5);
    }

    let analytic: Vec<f32> = grad.params().flat_map(|(_, g)| g.iter().copied()).collect();
    assert_eq!(analytic.len(), theta.len());
    for i in 0..theta.len() {
        let (mut p, mut m) = (theta.clone(), theta.clone());
        p[i] += FD_EPS;
        m[i] -= FD_EPS;
        let n = (ref_td_loss(&p, &critic, &batch, &mut trace)
            - ref_td_loss(&m, &critic, &batch, &mut trace))
            / (2.0 * FD_EPS);
        assert_grad_close(analytic[i], n, &format!("critic param {i}"));
    }
}

/// A sampled subset (every layer, weights and biases) of the paper-sized critic.
#[test]
fn paper_critic_gradient_matches_finite_differences_on_a_sample() {
    let mut rng = Pcg64Mcg::seed_from_u64(5);
    let critic = Critic::new(
        &CriticSpec {
            obs_dim: 4,
            act_dim: 1,
            hidden: HiddenSizes::PAPER,
        },
        &mut rng,
    );
    let [obs, action, target_q, w] = td_batch_data(&mut rng, 8, 4, 1);
    let batch = TdBatch {
        obs: &obs,
        action: &action,
        target_q: &target_q,
        is_weights: Some(&w),
    };
    let mut ws = CriticWorkspace::new();
    let mut grad = critic.zero_grad();
    critic.td_loss_backward(&batch, &mut ws, &mut grad);
    let theta = flat(&critic);
    let analytic: Vec<f32> = grad.params().flat_map(|(_, g)| g.iter().copied()).collect();
    // Offsets of each slice so that every one of the six slices is sampled.
    let mut starts = vec![0];
    for (_, p) in critic.params() {
        starts.push(starts.last().unwrap() + p.len());
    }
    let mut checked = 0;
    for s in 0..6 {
        for _ in 0..8 {
            let i = rng.random_range(starts[s]..starts[s + 1]);
            let (mut p, mut m) = (theta.clone(), theta.clone());
            p[i] += FD_EPS;
            m[i] -= FD_EPS;
            let (mut min_p, mut min_m) = (Trace::new(), Trace::new());
            let n = (ref_td_loss(&p, &critic, &batch, &mut min_p)
                - ref_td_loss(&m, &critic, &batch, &mut min_m))
                / (2.0 * FD_EPS);
            // With 700 units × 8 rows some pre-activation always sits near 0, so the
            // margin test of the small nets cannot hold; instead skip a sample whose
            // ±ε evaluations switch any ReLU (the difference would straddle a kink).
            if min_p.mask != min_m.mask {
                continue;
            }
            assert_grad_close(analytic[i], n, &format!("critic param {i} (slice {s})"));
            checked += 1;
        }
    }
    assert!(checked >= 40, "only {checked} samples away from kinks");
}

/// The actor's gradient through the critic: every actor parameter of a 3-5-4 actor
/// (2-d bounded action) against the f64 loss `−(1/K) Σ Q(s, μ(s))`.
#[test]
fn actor_gradient_through_critic_matches_finite_differences() {
    actor_gradient_check(6, false);
}

/// The same with batch normalisation in both networks (by the batch, as in training).
#[test]
fn normalised_actor_gradient_through_critic_matches_finite_differences() {
    actor_gradient_check(6, true);
}

fn actor_gradient_check(seed: u64, normed: bool) {
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let mut actor = small_actor(&mut rng);
    let mut critic = small_critic(&mut rng, 3, 2);
    if normed {
        actor = actor.with_batch_norm();
        critic = critic.with_batch_norm();
        randomise_norms(&mut actor, &mut rng);
        randomise_norms(&mut critic, &mut rng);
    }
    let k = 6;
    let obs = random_vec(&mut rng, k * 3, 1.5);
    let mut ws = Workspace::new();
    let mut grad = actor.zero_grad();
    let critic_before = critic.clone();
    let loss = actor_loss_backward(&actor, &critic, &obs, &mut ws, &mut grad);
    assert_eq!(critic, critic_before);

    let critic_theta = flat(&critic);
    let obs64 = to_f64(&obs);
    let loss_ref = |theta: &[f64], trace: &mut Trace| -> f64 {
        let a = ref_actor(theta, &actor, &obs64, trace);
        let q = ref_critic(&critic_theta, &critic, &obs64, &a, trace);
        -q.iter().sum::<f64>() / k as f64
    };
    let theta = flat(&actor);
    let mut trace = Trace::new();
    let l0 = loss_ref(&theta, &mut trace);
    assert!(
        trace.min_abs > KINK_MARGIN,
        "a ReLU pre-activation is {:e} from the kink",
        trace.min_abs
    );
    assert!((f64::from(loss) - l0).abs() <= 1e-5);
    let analytic: Vec<f32> = grad.params().flat_map(|(_, g)| g.iter().copied()).collect();
    for i in 0..theta.len() {
        let (mut p, mut m) = (theta.clone(), theta.clone());
        p[i] += FD_EPS;
        m[i] -= FD_EPS;
        let n = (loss_ref(&p, &mut trace) - loss_ref(&m, &mut trace)) / (2.0 * FD_EPS);
        assert_grad_close(analytic[i], n, &format!("actor param {i}"));
    }
    // The action gradient itself: dL/da_j = −(1/K) ∂Q/∂a.
    let a = ws.actor.action().to_vec();
    let d_action = ws.critic.d_action().to_vec();
    for i in 0..a.len() {
        let (mut p, mut m) = (to_f64(&a), to_f64(&a));
        p[i] += FD_EPS;
        m[i] -= FD_EPS;
        let qp: f64 = ref_critic(&critic_theta, &critic, &obs64, &p, &mut trace)
            .iter()
            .sum();
        let qm: f64 = ref_critic(&critic_theta, &critic, &obs64, &m, &mut trace)
            .iter()
            .sum();
        let n = -(qp - qm) / (2.0 * FD_EPS) / k as f64;
        assert_grad_close(d_action[i], n, &format!("dL/da {i}"));
    }
}

// ---------- Adam, soft updates ----------

fn unit_layer(w: f32, b: f32) -> Dense {
    let mut l = Dense::zeros(1, 1);
    l.weight_mut()[0] = w;
    l.bias_mut()[0] = b;
    l
}

fn grad_of(layer: &Dense, f: impl Fn(f32) -> f32) -> DenseGrad {
    // A gradient whose every entry is f(its parameter).
    let mut g = layer.zero_grad();
    let vals: Vec<f32> = layer.params().map(|(_, p)| f(p[0])).collect();
    for ((_, gs), v) in g.params_mut().zip(vals) {
        gs[0] = v;
    }
    g
}

/// On `f(θ) = θ²/2` (gradient θ) from θ = 1 with lr 0.1, hand-computed:
/// t=1: m=0.1, v=0.001, m̂=v̂=1 → θ = 1 − 0.1 = 0.9;
/// t=2: g=0.9, m=0.18, v=0.001809, m̂=0.18/0.19, v̂=0.001809/0.001999 → θ = 0.80041223;
/// t=3: → θ = 0.70158627. Tolerance 1e-6 (f32 rounding).
#[test]
fn adam_matches_hand_computed_steps() {
    let mut layer = unit_layer(1.0, 1.0);
    let mut adam = Adam::new(
        AdamConfig {
            lr: 0.1,
            ..AdamConfig::default()
        },
        &layer,
    );
    for want in [0.9, 0.800_412_23, 0.701_586_27] {
        let g = grad_of(&layer, |p| p);
        adam.step(&mut layer, &g);
        assert!(
            (layer.weight()[0] - want).abs() < 1e-6,
            "{} vs {want}",
            layer.weight()[0]
        );
        assert!((layer.bias()[0] - want).abs() < 1e-6);
    }
    assert_eq!(adam.step_count(), 3);
}

/// With zero loss gradient, L2 decay pulls weights toward 0 from either side and leaves
/// biases alone.
#[test]
fn adam_weight_decay_shrinks_weights_not_biases() {
    for w0 in [0.5f32, -0.5] {
        let mut layer = unit_layer(w0, 0.7);
        let mut adam = Adam::new(
            AdamConfig {
                lr: 0.01,
                weight_decay: 1e-2,
                ..AdamConfig::default()
            },
            &layer,
        );
        let zero = layer.zero_grad();
        let mut prev = w0.abs();
        for _ in 0..5 {
            adam.step(&mut layer, &zero);
            let w = layer.weight()[0];
            assert_eq!(w.signum(), w0.signum());
            assert!(w.abs() < prev, "|w| must shrink: {w}");
            prev = w.abs();
        }
        assert_eq!(layer.bias()[0], 0.7);
    }
}

/// A parameter whose gradient stays exactly 0 has its moments decay; they are flushed to
/// 0 instead of going subnormal (a 25× slowdown on x86), and the parameter stays put.
#[test]
fn adam_moments_never_go_subnormal() {
    let mut layer = unit_layer(0.3, -0.2);
    let mut adam = Adam::new(AdamConfig::default(), &layer);
    let g = grad_of(&layer, |_| 1.0);
    adam.step(&mut layer, &g);
    let zero = layer.zero_grad();
    for _ in 0..2000 {
        adam.step(&mut layer, &zero);
        let moments = adam.first_moments().iter().chain(adam.second_moments());
        assert!(moments.clone().all(|x| !x.is_subnormal()));
    }
    assert_eq!(
        adam.first_moments(),
        [0.0, 0.0],
        "0.9^2000 is far below f32's normal range"
    );
    assert!(layer.is_finite());
}

#[test]
fn soft_update_formula() {
    let mut rng = Pcg64Mcg::seed_from_u64(9);
    let source = small_critic(&mut rng, 3, 1);
    let original = small_critic(&mut rng, 3, 1);

    let mut t = original.clone();
    soft_update(&mut t, &source, 0.0);
    assert_eq!(t, original, "τ = 0 keeps the target bit for bit");

    let mut t = original.clone();
    soft_update(&mut t, &source, 1.0);
    assert_eq!(t, source, "τ = 1 copies the source bit for bit");

    let tau = 0.25f32;
    let mut t = original.clone();
    soft_update(&mut t, &source, tau);
    for ((new, old), src) in flat(&t).iter().zip(flat(&original)).zip(flat(&source)) {
        let want = f64::from(tau) * src + (1.0 - f64::from(tau)) * old;
        assert!(
            (new - want).abs() <= 1e-7 * (1.0 + want.abs()),
            "{new} vs {want}"
        );
    }
}

// ---------- initialisation, determinism, checkpoints ----------

#[test]
fn initialisation_bounds() {
    let mut rng = Pcg64Mcg::seed_from_u64(10);
    let actor = Actor::new(
        &ActorSpec {
            obs_dim: 4,
            hidden: HiddenSizes::PAPER,
            action_low: vec![-1.0],
            action_high: vec![1.0],
        },
        &mut rng,
    );
    let critic = Critic::new(
        &CriticSpec {
            obs_dim: 4,
            act_dim: 1,
            hidden: HiddenSizes::PAPER,
        },
        &mut rng,
    );
    for (name, layers) in [("actor", actor.layers()), ("critic", critic.layers())] {
        for (k, layer) in layers.iter().enumerate() {
            let bound = if k < 2 {
                1.0 / (layer.in_dim() as f32).sqrt()
            } else {
                FINAL_LAYER_INIT
            };
            for (kind, p) in layer.params() {
                assert!(
                    p.iter().all(|x| x.abs() <= bound),
                    "{name} layer {k} {kind:?} out of ±{bound}"
                );
                if p.len() >= 64 {
                    // Uniform over the whole range: the extremes are reached and the
                    // mean is near 0.
                    let max = p.iter().fold(0.0f32, |m, x| m.max(x.abs()));
                    let mean = p.iter().sum::<f32>() / p.len() as f32;
                    assert!(
                        max > 0.9 * bound,
                        "{name} layer {k} {kind:?} max {max} vs {bound}"
                    );
                    assert!(
                        mean.abs() < 0.3 * bound,
                        "{name} layer {k} {kind:?} mean {mean}"
                    );
                }
            }
        }
    }
    assert_eq!(
        critic.layers()[1].in_dim(),
        401,
        "the action joins at layer 2"
    );
    assert!(actor.is_finite() && critic.is_finite());
}

#[test]
fn same_seed_same_bits_and_update_is_deterministic() {
    let spec = CriticSpec {
        obs_dim: 4,
        act_dim: 1,
        hidden: HiddenSizes::SMALL,
    };
    let c1 = Critic::new(&spec, &mut Pcg64Mcg::seed_from_u64(11));
    let c2 = Critic::new(&spec, &mut Pcg64Mcg::seed_from_u64(11));
    let c3 = Critic::new(&spec, &mut Pcg64Mcg::seed_from_u64(12));
    assert_eq!(c1, c2);
    assert_ne!(c1, c3);

    let run = |mut critic: Critic| -> (Critic, Vec<f32>) {
        let mut rng = Pcg64Mcg::seed_from_u64(13);
        let [obs, action, target_q, w] = td_batch_data(&mut rng, 32, 4, 1);
        let mut ws = CriticWorkspace::new();
        let mut grad = critic.zero_grad();
        let mut adam = Adam::new(AdamConfig::default(), &critic);
        let mut deltas = Vec::new();
        for _ in 0..5 {
            let b = TdBatch {
                obs: &obs,
                action: &action,
                target_q: &target_q,
                is_weights: Some(&w),
            };
            critic.td_loss_backward(&b, &mut ws, &mut grad);
            adam.step(&mut critic, &grad);
            deltas.extend_from_slice(ws.td_error());
        }
        (critic, deltas)
    };
    let (a, da) = run(c1);
    let (b, db) = run(c2);
    assert_eq!(a, b);
    assert_eq!(
        da.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
        db.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
    );
}

#[test]
fn checkpoints_round_trip_and_reject_bad_shapes() {
    let mut rng = Pcg64Mcg::seed_from_u64(14);
    let mut actor = small_actor(&mut rng);
    let critic = small_critic(&mut rng, 3, 2);
    let mut adam = Adam::new(AdamConfig::default(), &actor);
    let mut ws = Workspace::new();
    let mut grad = actor.zero_grad();
    let obs = random_vec(&mut rng, 4 * 3, 1.0);
    actor_loss_backward(&actor, &critic, &obs, &mut ws, &mut grad);
    adam.step(&mut actor, &grad);

    let json = serde_json::to_string(&(&actor, &critic, &adam)).unwrap();
    let (actor2, critic2, adam2): (Actor, Critic, Adam) = serde_json::from_str(&json).unwrap();
    assert_eq!((&actor2, &critic2, &adam2), (&actor, &critic, &adam));
    assert_eq!(adam2.step_count(), 1);

    // A layer whose weight count disagrees with its shape, and a critic whose layers do
    // not chain, are refused.
    let bad = r#"{"in_dim":2,"out_dim":2,"weight":[1,2,3],"bias":[0,0]}"#;
    assert!(serde_json::from_str::<Dense>(bad).is_err());
    let mut v: serde_json::Value = serde_json::to_value(&critic).unwrap();
    v["act_dim"] = 3.into();
    assert!(serde_json::from_value::<Critic>(v).is_err());
}

#[test]
fn is_finite_detects_nan() {
    let mut rng = Pcg64Mcg::seed_from_u64(15);
    let mut critic = small_critic(&mut rng, 3, 1);
    assert!(critic.is_finite());
    critic.layers_mut()[1].bias_mut()[2] = f32::NAN;
    assert!(!critic.is_finite());
    critic.layers_mut()[1].bias_mut()[2] = f32::INFINITY;
    assert!(!critic.is_finite());
}

/// A 32-32 critic regresses a fixed smooth target `Q*(s, a) = sin(s₀) + s₁·a − 0.5·s₂²`
/// on 256 fixed samples (minibatches of 64, Adam lr 1e-3, 1500 steps); its full-data
/// loss must fall by a factor of at least 20.
#[test]
fn small_critic_overfits_a_fixed_target() {
    let mut rng = Pcg64Mcg::seed_from_u64(16);
    let mut critic = Critic::new(
        &CriticSpec {
            obs_dim: 3,
            act_dim: 1,
            hidden: HiddenSizes { h1: 32, h2: 32 },
        },
        &mut rng,
    );
    let n = 256;
    let obs = random_vec(&mut rng, n * 3, 1.5);
    let action = random_vec(&mut rng, n, 1.0);
    let target: Vec<f32> = (0..n)
        .map(|j| {
            obs[3 * j].sin() + obs[3 * j + 1] * action[j] - 0.5 * obs[3 * j + 2] * obs[3 * j + 2]
        })
        .collect();
    let mut ws = CriticWorkspace::new();
    let mut grad = critic.zero_grad();
    let mut adam = Adam::new(AdamConfig::default(), &critic);
    let full = TdBatch {
        obs: &obs,
        action: &action,
        target_q: &target,
        is_weights: None,
    };
    let initial = critic.td_loss_backward(&full, &mut ws, &mut grad);
    for step in 0..1500 {
        let s = (step % 4) * 64;
        let b = TdBatch {
            obs: &obs[s * 3..(s + 64) * 3],
            action: &action[s..s + 64],
            target_q: &target[s..s + 64],
            is_weights: None,
        };
        critic.td_loss_backward(&b, &mut ws, &mut grad);
        adam.step(&mut critic, &grad);
    }
    let last = critic.td_loss_backward(&full, &mut ws, &mut grad);
    assert!(last < initial / 20.0, "loss {initial} → {last}");
    assert!(critic.is_finite());
}
