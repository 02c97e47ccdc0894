"""Options of the pooling algorithms against exact answers: the paper's step unchanged, the pooled
reading = the paper's run read at the pooled Gaussian, the invariants of pooling, consensus on
measurements = the centralized posterior mean once the rounds have mixed, marginal = full on the
complete graph for every option, the round protocol, the split prior, fastest-mixing weights, the
causal reference."""

from __future__ import annotations

import numpy as np
import pytest

from dmsmd_ros.bench.causal import causal_means
from dmsmd_ros.core import measurements as meas
from dmsmd_ros.core.algorithms import centralized, full_state, marginal
from dmsmd_ros.core.algorithms.base import AgentContext, StepInputError, at_reading, noise_information, prior_over
from dmsmd_ros.core.gaussian import InfoGaussian, mean
from dmsmd_ros.core.measurements import likelihood_update
from dmsmd_ros.core.pooling import CONSENSUS_ON_MEASUREMENTS, PAPER, PoolingOptions, PoolingOptionsError
from dmsmd_ros.core.scenario import (
    Prior,
    ScenarioError,
    dump_scenario,
    make_scenario,
    scenario_from_dict,
    scenario_from_yaml,
)
from dmsmd_ros.core.simulation import agent_contexts, route, simulate
from dmsmd_ros.core.step_size import StepSize
from dmsmd_ros.core.vectorized import make_engine
from dmsmd_ros.core.weights import (
    WeightsError,
    check_doubly_stochastic,
    fastest_mixing,
    metropolis_hastings,
    second_largest_modulus,
)

CM = CONSENSUS_ON_MEASUREMENTS


def _opts(**kw) -> PoolingOptions:
    return PoolingOptions(**{**CM.__dict__, **kw})


def _embedded(beliefs: list[InfoGaussian], n: int, d: int) -> tuple[np.ndarray, np.ndarray]:
    """``sum_i E_i Lambda_i E_i^T`` and ``sum_i E_i eta_i``."""
    big_s, big_v = np.zeros((n * d, n * d)), np.zeros(n * d)
    for g in beliefs:
        idx = (np.asarray(g.var_ids)[:, None] * d + np.arange(d)).ravel()
        big_s[np.ix_(idx, idx)] += g.info
        big_v[idx] += g.eta
    return big_s, big_v


def test_the_paper_step_is_unchanged():
    """step = combine + adapt = pooling then the likelihood with alpha_t, bit for bit."""
    sc = make_scenario("ring", 8, noise=2.0, pooling=PAPER)
    z = meas.generate(sc, 3, 3)
    for alg in (marginal, full_state):
        ctxs = agent_contexts(sc)
        states, outs = zip(*[alg.init(c) for c in ctxs], strict=True)
        for t in range(3):
            inbox = route(list(outs), sc.n)
            new = []
            for i, c in enumerate(ctxs):
                zs = meas.for_agent(sc, z[t], i, t)
                s1, o1 = alg.step(c, states[i], inbox[i], zs)
                pooled, _ = alg.combine(c, states[i], inbox[i])
                s2, o2 = alg.adapt(c, pooled, zs)
                old = likelihood_update(alg.pool(c, states[i], inbox[i]), zs, c.alpha(t), noise_information)
                np.testing.assert_array_equal(s1.belief.info, s2.belief.info)
                np.testing.assert_array_equal(s1.belief.eta, s2.belief.eta)
                np.testing.assert_array_equal(s1.belief.info, old.info)
                np.testing.assert_array_equal(s1.belief.eta, old.eta)
                assert [(m.receiver, m.step) for m in o1] == [(m.receiver, m.step) for m in o2]
                assert [m.round for m in o1] == [0] * len(o1) and s1.round == 0 and s1.step == t + 1
                new.append((s1, o1))
            states, outs = zip(*new, strict=True)


@pytest.mark.parametrize("algorithm", ["marginal", "full"])
def test_pooled_reading_is_the_paper_run_read_at_the_pooled_gaussian(algorithm):
    sc = make_scenario("geometric", 10, noise=2.0, seed=2, pooling=PAPER)
    paper = simulate(sc, algorithm, 30, seed=4, path="agents")
    pooled = simulate(sc.with_options(pooling=PoolingOptions(estimate="pooled")), algorithm, 30, seed=4,
                      path="agents")
    alg = marginal if algorithm == "marginal" else full_state
    ctxs = agent_contexts(sc)
    # rebuild the paper's states at T from its final beliefs, pool them once: the pooled reading at T
    states = [alg.MarginalState(30, g, marginal.generate_messages(c, 30, g)) if algorithm == "marginal"
              else alg.FullState(30, g) for c, g in zip(ctxs, paper.final, strict=True)]
    outs = [alg.restart_at(c, s, 30)[1] for c, s in zip(ctxs, states, strict=True)]
    inbox = route(outs, sc.n)
    for i, c in enumerate(ctxs):
        v = alg.pool(c, states[i], inbox[i])
        np.testing.assert_allclose(pooled.final[i].info, v.info, rtol=0, atol=1e-12 * np.abs(v.info).max())
        np.testing.assert_allclose(pooled.final[i].eta, v.eta, rtol=0, atol=1e-12 * np.abs(v.eta).max())
    # and the same measurements, bytes and the same number of recorded steps
    np.testing.assert_array_equal(paper.floats_sent, pooled.floats_sent)
    assert pooled.trace.means[0].shape == paper.trace.means[0].shape


def test_pooling_keeps_the_embedded_information_sums():
    """The invariants behind consensus on measurements (marginal.py): one round keeps
    sum_i E_i Lambda_i E_i^T and sum_i E_i eta_i."""
    sc = make_scenario("geometric", 12, noise=1.0, seed=5, pooling=_opts(rounds=3))
    ctxs = agent_contexts(sc)
    states, outs = zip(*[marginal.init(c) for c in ctxs], strict=True)
    z = meas.generate(sc, 1, 4)
    for t in range(4):
        for _ in range(3):
            before = _embedded([s.belief for s in states], sc.n, sc.d)
            inbox = route(list(outs), sc.n)
            states, outs = zip(*[marginal.combine(c, s, inbox[i]) for i, (c, s) in enumerate(zip(ctxs, states,
                                                                                               strict=True))],
                               strict=True)
            after = _embedded([s.belief for s in states], sc.n, sc.d)
            np.testing.assert_allclose(after[0], before[0], rtol=0, atol=1e-10 * np.abs(before[0]).max())
            np.testing.assert_allclose(after[1], before[1], rtol=0, atol=1e-10 * np.abs(before[1]).max())
        states, outs = zip(*[marginal.adapt(c, s, meas.for_agent(sc, z[t], i, t))
                             for i, (c, s) in enumerate(zip(ctxs, states, strict=True))], strict=True)
    # ... and the network holds c times the centralized posterior (split prior, scale n)
    s_sum, v_sum = _embedded([s.belief for s in states], sc.n, sc.d)
    post = centralized.posterior(sc, z)
    np.testing.assert_allclose(s_sum, sc.n * post.info, rtol=0, atol=1e-9 * np.abs(post.info).max() * sc.n)
    np.testing.assert_allclose(v_sum, sc.n * post.eta, rtol=0, atol=1e-9 * np.abs(post.eta).max() * sc.n)


@pytest.mark.parametrize("graph, n", [("ring", 8), ("line", 6), ("geometric", 10)])
def test_consensus_on_measurements_reaches_the_centralized_mean_once_mixed(graph, n):
    """Pooling alone converges to the marginal consensus manifold, whose mean is the centralized
    posterior's (one linear solve): marginal form on any graph; the full-state form also has its
    information.  The paper's unsplit prior and c = 1 give another mean."""
    steps = 4
    sc = make_scenario(graph, n, noise=2.0, seed=1, pooling=CM)
    z = meas.generate(sc, 7, steps)
    post = centralized.posterior(sc, z)
    mu_c = mean(post)

    def mixed(scenario, algorithm):
        eng = make_engine(scenario, algorithm)
        for t in range(steps):
            eng.step(z[t], 1.0)
        for _ in range(3000):  # the rounds of step T, until the disagreement is gone
            eng.combine()
        return [eng.belief(i) for i in range(n)]

    for algorithm in ("marginal", "full"):
        for g in mixed(sc, algorithm):
            np.testing.assert_allclose(mean(g), mu_c[list(g.var_ids)], rtol=0, atol=1e-9)
            if algorithm == "full":
                np.testing.assert_allclose(g.info, post.info, rtol=0, atol=1e-9 * np.abs(post.info).max())
    paper = mixed(sc.with_options(pooling=PAPER), "marginal")
    assert max(float(np.abs(mean(g) - mu_c[list(g.var_ids)]).max()) for g in paper) > 1e-6


@pytest.mark.parametrize("pooling", [CM, _opts(rounds=2), PoolingOptions(estimate="pooled"),
                                     PoolingOptions(likelihood_scale=3.5, rounds=2),
                                     PoolingOptions(likelihood_scale="n", split_prior=True)],
                         ids=lambda p: p.label())
def test_marginal_on_the_complete_graph_is_full_state_for_every_option(pooling):
    sc = make_scenario("complete", 8, noise=2.0, pooling=pooling)
    a = simulate(sc, "marginal", 40, seed=2, path="agents")
    b = simulate(sc, "full", 40, seed=2, path="agents")
    for i in range(8):
        np.testing.assert_allclose(a.final[i].info, b.final[i].info, rtol=1e-12)
        np.testing.assert_allclose(a.final[i].eta, b.final[i].eta, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(a.trace.means[i], b.trace.means[i], rtol=0, atol=1e-12 * 30)


def test_split_prior_holds_c_times_the_centralized_prior():
    sc = make_scenario("geometric", 9, seed=4, pooling=CM)
    ctxs = agent_contexts(sc)
    s_sum, v_sum = _embedded([marginal.init(c)[0].belief for c in ctxs], sc.n, sc.d)
    joint = centralized.prior(sc)
    np.testing.assert_allclose(s_sum, sc.n * joint.info, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(v_sum, sc.n * joint.eta, rtol=1e-12, atol=1e-9)
    full = _embedded([full_state.init(c)[0].belief for c in ctxs], sc.n, sc.d)
    np.testing.assert_allclose(full[0], sc.n * joint.info, rtol=1e-12, atol=1e-12)
    # without the split the prior is the paper's
    paper = make_scenario("geometric", 9, seed=4, pooling=PAPER)
    c0 = AgentContext.from_scenario(paper, 0)
    np.testing.assert_array_equal(marginal.init(c0)[0].belief.info, prior_over(c0, c0.variables).info)


def test_the_round_protocol():
    sc = make_scenario("ring", 6, pooling=_opts(rounds=2))
    ctxs = agent_contexts(sc)
    c = ctxs[1]
    s, out = marginal.init(c)
    assert not at_reading(c, s) and {m.round for m in out} == {0}
    inbox = route([marginal.init(x)[1] for x in ctxs], sc.n)[1]
    with pytest.raises(StepInputError, match="combine k times"):
        marginal.step(c, s, inbox, [])
    with pytest.raises(StepInputError, match="combine before adapting"):
        marginal.adapt(c, s, [])
    s1, out1 = marginal.combine(c, s, inbox)
    assert s1.round == 1 and {m.round for m in out1} == {1} and not at_reading(c, s1)
    with pytest.raises(StepInputError, match="round 0 of step 0, not round 1"):
        marginal.combine(c, s1, inbox)  # round-0 messages for round 1
    inbox1 = {j: m for j, m in inbox.items()}
    inbox1 = {j: type(m)(m.sender, m.receiver, m.step, m.gaussian, 1) for j, m in inbox1.items()}
    s2, out2 = marginal.combine(c, s1, inbox1)
    assert s2.round == 2 and out2 == [] and at_reading(c, s2)
    with pytest.raises(StepInputError, match="adapt with the measurements next"):
        marginal.combine(c, s2, inbox1)
    s3, out3 = marginal.adapt(c, s2, meas.for_agent(sc, meas.generate_step(sc, 0, 0), 1, 0))
    assert (s3.step, s3.round) == (1, 0) and {(m.step, m.round) for m in out3} == {(1, 0)}
    r, rout = marginal.restart_at(c, s2, 7, round=1)
    assert (r.step, r.round) == (7, 1) and {(m.step, m.round) for m in rout} == {(7, 1)}
    with pytest.raises(StepInputError):
        full_state.restart_at(c, full_state.init(c)[0], 7, round=2)
    # the updated reading is read after adapt
    cu = AgentContext.from_scenario(sc.with_options(pooling=_opts(rounds=2, estimate="updated")), 1)
    assert at_reading(cu, s3) and not at_reading(cu, s2)


def test_rounds_send_k_messages_per_neighbour_and_step():
    sc = make_scenario("ring", 8, pooling=_opts(rounds=3))
    one = simulate(sc.with_options(pooling=CM), "marginal", 5, seed=1, path="agents", record="none")
    three = simulate(sc, "marginal", 5, seed=1, path="agents", record="none")
    np.testing.assert_array_equal(three.floats_sent, 3 * one.floats_sent)
    # bytes: the CDR sizes of the messages, whose version-2 header carries the round (one float64 more)
    n_out = np.array([len(nb) for nb in sc.neighbors])
    np.testing.assert_array_equal(three.bytes_sent, 3 * (one.bytes_sent + 8 * n_out))
    assert (one.bytes_sent > 8 * one.floats_sent).all()


def test_pooling_options_are_validated_with_the_key_named():
    for bad, key in (({"rounds": 0}, "rounds"), ({"likelihood_scale": "m"}, "likelihood_scale"),
                     ({"likelihood_scale": 0}, "likelihood_scale"), ({"estimate": "mean"}, "estimate"),
                     ({"split_prior": "yes"}, "split_prior"), ({"roundz": 1}, "roundz")):
        with pytest.raises(ScenarioError, match=f"estimation.{key}"):
            scenario_from_dict({"agents": 5, "graph": {"kind": "ring"}, "estimation": bad})
    with pytest.raises(PoolingOptionsError):
        PoolingOptions(rounds=True)
    sc = scenario_from_dict({"agents": 5, "graph": {"kind": "ring"}, "weights": "fastest",
                             "estimation": {"estimate": "pooled", "likelihood_scale": "n", "rounds": 2,
                                            "split_prior": True}})
    back = scenario_from_yaml(dump_scenario(sc))
    assert back.pooling == sc.pooling == _opts(rounds=2) and back.weights_method == "fastest"
    assert abs(back.weights - sc.weights).max() == 0
    assert sc.pooling.scale(sc.n) == 5.0 and PoolingOptions(likelihood_scale=2).scale(5) == 2.0


def test_fastest_mixing_weights_mix_faster_and_are_valid():
    for graph in ("ring", "line", "circulant_1_2", "geometric"):
        sc = make_scenario(graph, 8 if graph != "geometric" else 15, seed=2)
        a = fastest_mixing(sc.n, sc.edges)
        check_doubly_stochastic(a, sc.n, sc.edges)
        assert a.min() >= 0 and a.diagonal().min() >= 1e-2 - 1e-12
        mh = second_largest_modulus(metropolis_hastings(sc.n, sc.edges))
        assert second_largest_modulus(a) <= mh
        if graph == "ring":
            # the fastest-mixing chain on the even cycle: lambda_2 = -lambda_n at w = 2 / (4 + 2 - 2 cos(2 pi / n))
            assert second_largest_modulus(a) < 0.75 < mh
        np.testing.assert_array_equal(a.toarray(), fastest_mixing(sc.n, sc.edges).toarray())  # deterministic
    with pytest.raises(WeightsError, match="at most"):
        fastest_mixing(201, tuple((i, i + 1) for i in range(200)))


def test_the_causal_reference():
    """With as many rounds as the diameter it is the centralized posterior at every step; with one it
    cannot know what has not had time to arrive."""
    sc = make_scenario("line", 6, noise=2.0, pooling=PAPER)
    z = meas.generate(sc, 3, 20)
    central = simulate(sc, "centralized", 20, seed=3, record="own", measurements=z).trace.own_means
    np.testing.assert_allclose(causal_means(sc, z, rounds=5), central, rtol=0, atol=1e-9)
    one = causal_means(sc, z, rounds=1)
    assert np.abs(one[-1] - central[-1]).max() > 1e-6
    # agent 5 is 5 hops from the anchor: until data count 4 its estimate does not depend on the anchor's prior
    weak = sc.with_options(prior=Prior(anchor_information=sc.prior.information))
    other = causal_means(weak, z, rounds=1)
    np.testing.assert_allclose(other[:4, 5], one[:4, 5], rtol=0, atol=1e-9)
    assert np.abs(other[4, 5] - one[4, 5]).max() > 1e-3


RANGE = {"model": "range", "sigma": 0.1}


def _range_scenario(graph: str, n: int, pooling: PoolingOptions):
    return make_scenario(graph, n, anchors=[0, 3, 5] if n > 6 else [0, 2, 4], measurement=RANGE,
                         prior=Prior(mean="centroid"), step_size=StepSize("ramp", 1.0, 10), pooling=pooling)


@pytest.mark.parametrize("algorithm", ["marginal", "full"])
@pytest.mark.parametrize("pooling", [CM, _opts(rounds=2), PoolingOptions(estimate="pooled", likelihood_scale=2.0)],
                         ids=lambda p: p.label())
def test_gvi_likelihoods_take_the_options_too(algorithm, pooling):
    """Range measurements (GVI updates): vectorized = per-agent for every option, 1e-12."""
    sc = _range_scenario("circulant_1_2", 8, pooling)
    a = simulate(sc, algorithm, 30, seed=3, path="agents", record="none")
    b = simulate(sc, algorithm, 30, seed=3, path="vectorized", record="none")
    for ga, gb in zip(a.final, b.final, strict=True):
        np.testing.assert_allclose(gb.info, ga.info, rtol=0, atol=1e-12 * np.abs(ga.info).max())
        np.testing.assert_allclose(gb.eta, ga.eta, rtol=0, atol=1e-12 * np.abs(ga.eta).max())


def test_gvi_marginal_equals_full_state_on_the_complete_graph_with_the_efficient_method():
    sc = _range_scenario("complete", 6, _opts(rounds=2))
    a = simulate(sc, "marginal", 30, seed=1, path="agents", record="none")
    b = simulate(sc, "full", 30, seed=1, path="agents", record="none")
    for ga, gb in zip(a.final, b.final, strict=True):
        np.testing.assert_allclose(ga.info, gb.info, rtol=0, atol=1e-12 * np.abs(gb.info).max())
        np.testing.assert_allclose(ga.eta, gb.eta, rtol=0, atol=1e-12 * np.abs(gb.eta).max())


def test_the_batch_command_takes_the_options(tmp_path, capsys):
    from dmsmd_ros import batch
    from dmsmd_ros.core.results import load_results

    out = tmp_path / "cm.npz"
    assert batch.main(["--agents", "8", "--graph", "ring", "--steps", "20", "--estimate", "pooled",
                       "--likelihood-scale", "n", "--split-prior", "--rounds", "2", "--weights", "fastest",
                       "--out", str(out)]) == 0
    assert "pooled c=n k=2 split" in capsys.readouterr().out
    sc = scenario_from_yaml(str(load_results(out)["scenario_yaml"]))
    assert sc.pooling == _opts(rounds=2) and sc.weights_method == "fastest"
    # a scenario file's block, overridden by a flag
    path = tmp_path / "s.yaml"
    path.write_text(dump_scenario(make_scenario("ring", 6, pooling=_opts(rounds=3))))
    assert batch.main(["--scenario", str(path), "--steps", "5", "--rounds", "1", "--out", str(out)]) == 0
    assert scenario_from_yaml(str(load_results(out)["scenario_yaml"])).pooling == CM
    for flag, value in (("--rounds", "0"), ("--likelihood-scale", "-2"), ("--likelihood-scale", "nan")):
        assert batch.main(["--agents", "8", "--graph", "ring", "--steps", "5", flag, value, "--out", str(out)]) == 2
        assert f"error: {flag}:" in capsys.readouterr().err
