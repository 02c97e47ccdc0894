"""Wire format: exact round trips, CDR identical to rclpy's serializer, every rejection named."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from dmsmd_ros.core.algorithms import Message
from dmsmd_ros.core.gaussian import InfoGaussian
from dmsmd_ros.core.measurements import Measurement
from dmsmd_ros.ros.interfaces import cdr, topics, wire
from dmsmd_ros.ros.interfaces.wire import Expect, WireError

pytestmark = pytest.mark.ros


def _message(step=4, ids=(1, 2, 3)):
    rng = np.random.default_rng(0)
    k = 2 * len(ids)
    a = rng.normal(size=(k, k))
    info = a @ a.T + k * np.eye(k)
    return Message(2, 3, step, InfoGaussian(ids, info, rng.normal(size=k), 2))


EXPECT = Expect("marginal", 2, 3, 2, 8, (1, 2, 3))


def test_marginal_round_trip_is_exact():
    m = _message()
    back = wire.decode_message(wire.encode_message(m, "marginal"), EXPECT)
    assert (back.sender, back.receiver, back.step, back.gaussian.var_ids) == (2, 3, 4, (1, 2, 3))
    np.testing.assert_array_equal(back.gaussian.info, m.gaussian.info)
    np.testing.assert_array_equal(back.gaussian.eta, m.gaussian.eta)


def test_our_cdr_bytes_are_rclpys():
    raw = wire.encode_message(_message(), "marginal")
    msg = deserialize_message(raw, wire.Float64MultiArray)
    assert [d.label for d in msg.layout.dim] == list(wire.MARGINAL_SECTIONS)
    again = serialize_message(msg)
    assert len(again) == len(raw)
    a, b = cdr.decode(again), cdr.decode(raw)
    assert a.dims == b.dims and np.array_equal(a.data, b.data)
    # and the object path decodes the same
    assert wire.decode_message(msg, EXPECT).gaussian.var_ids == (1, 2, 3)


REL = wire.MeasurementExpect(3, {2: "relative", 4: "relative"}, 2, 2)
#: agent 3 measures the range of 2 and the bearing of 4 (the scenario's width: 2, relative or range_bearing)
MIXED = wire.MeasurementExpect(3, {2: "range", 4: "bearing"}, 2, 1)


def _nonlinear(z2: float, z4: float, sigma2: float = 0.1, sigma4: float = 0.02, code2: int = 2, code4: int = 3,
               step: int = 7) -> bytes:
    return wire.encode_measurement_arrays(3, step, np.array([2.0, 4.0]), np.array([float(code2), float(code4)]),
                                          np.array([[z2], [z4]]), np.array([[[sigma2**2]], [[sigma4**2]]]), 2)


def test_range_and_bearing_measurements_round_trip():
    batch = wire.decode_measurements(_nonlinear(3.5, -2.0), MIXED)
    assert [(r.target, r.model) for r in batch.rows] == [(2, "range"), (4, "bearing")]
    assert batch.rows[0].z.tolist() == [3.5] and batch.rows[1].z.tolist() == [-2.0]
    np.testing.assert_array_equal(batch.rows[1].noise_cov, [[0.02**2]])
    assert len(_nonlinear(3.5, -2.0)) == MIXED.max_bytes
    # the Measurement path pads as the array path does
    rows = [Measurement(3, 2, 7, np.array([3.5]), np.array([[0.1**2]]), "range"),
            Measurement(3, 4, 7, np.array([-2.0]), np.array([[0.02**2]]), "bearing")]
    assert wire.encode_measurements(3, 7, rows, 2) == _nonlinear(3.5, -2.0)


@pytest.mark.parametrize(
    "raw, reason",
    [
        (_nonlinear(-0.5, 0.0), "measurement_limits"),  # a negative range
        (_nonlinear(np.nan, 0.0), "non_finite"),
        (_nonlinear(1.0, 3.5), "measurement_limits"),  # a bearing outside (-pi, pi]
        (_nonlinear(1.0, -np.pi), "measurement_limits"),  # -pi is outside, pi inside
        (_nonlinear(1.0, 0.0, sigma2=0.0), "indefinite"),  # sigma = 0
        (_nonlinear(1.0, 0.0, code2=3), "model"),  # a bearing where the scenario says range
        (_nonlinear(1.0, 0.0, code4=77), "model"),  # an unknown model code
        (_nonlinear(1.0, 0.0, code4=2.5), "model"),
    ],
)
def test_bad_nonlinear_measurements_are_rejected(raw, reason):
    with pytest.raises(WireError) as exc:
        wire.decode_measurements(raw, MIXED)
    assert exc.value.reason == reason, exc.value.detail


def test_a_bearing_of_pi_is_accepted():
    assert wire.decode_measurements(_nonlinear(1.0, np.pi), MIXED).rows[1].z.tolist() == [np.pi]


def test_padding_and_width_are_checked():
    rows = [Measurement(3, 2, 7, np.array([3.5]), np.array([[0.01]]), "range")]
    two = wire.MeasurementExpect(3, {2: "range", 4: "relative"}, 2, 2)
    raw = wire.encode_measurements(3, 7, rows, 2, z_width=2)
    assert wire.decode_measurements(raw, two).rows[0].z.tolist() == [3.5]
    with pytest.raises(WireError) as exc:  # the scenario's width is 2, this message has 1
        wire.decode_measurements(wire.encode_measurements(3, 7, rows, 2), two)
    assert exc.value.reason in ("malformed", "dimension")
    f = cdr.decode(raw)
    data = f.data.copy()
    data[6 + 3] = 1.0  # the padded second z component of a range
    with pytest.raises(WireError, match="padding"):
        wire.decode_measurements(cdr.encode(f.dims, data), two)
    data = f.data.copy()
    data[6 + 4 + 1] = 0.5  # off the 1x1 block of its noise covariance
    with pytest.raises(WireError, match="identity"):
        wire.decode_measurements(cdr.encode(f.dims, data), two)


def test_measurements_round_trip():
    rows = [Measurement(3, 2, 7, np.array([1.0, -2.0]), np.array([[2.0, 0.3], [0.3, 1.0]])),
            Measurement(3, 4, 7, np.array([0.5, 0.25]), np.eye(2))]
    batch = wire.decode_measurements(wire.encode_measurements(3, 7, rows, 2), REL)
    assert batch.step == 7 and [r.target for r in batch.rows] == [2, 4]
    np.testing.assert_array_equal(batch.rows[0].noise_cov, rows[0].noise_cov)
    np.testing.assert_array_equal(batch.rows[1].z, rows[1].z)


def _with(raw: bytes, change) -> bytes:
    f = cdr.decode(raw)
    data = f.data.copy()
    dims = list(f.dims)
    out = change(dims, data)
    if out is not None:
        dims, data = out
    return cdr.encode(dims, data)


def _set(index, value):
    def change(dims, data):
        data[index] = value
    return change


H = 7  # header length; var_ids start at 7, eta at 10, information at 16


@pytest.mark.parametrize(
    "change, reason",
    [
        (_set(H + 3 + 2, np.nan), "non_finite"),
        (_set(H + 3 + 6 + 1, np.inf), "non_finite"),
        (_set(H + 3 + 6, 1e300), "magnitude"),
        (_set(0, 2.0), "version"),
        (_set(1, 3.0), "algorithm"),
        (_set(2, 5.0), "sender_mismatch"),
        (_set(3, 4.0), "receiver_mismatch"),
        (_set(4, 1.5), "malformed"),
        (_set(4, -1.0), "malformed"),
        (_set(5, 3.0), "dimension"),
        (_set(H, 7.0), "variables"),
        (_set(H, 2.0), "variables"),
        (_set(H, 99.0), "variables"),
        (_set(H + 3 + 6 + 1, 1234.5), "asymmetric"),
        (lambda dims, data: (dims[:3], data[: sum(d[1] for d in dims[:3])]), "malformed"),
        (lambda dims, data: (dims, data[:-1]), "malformed"),
        (lambda dims, data: ([("head", 7, 7), *dims[1:]], data), "malformed"),
    ],
)
def test_rejections_name_the_reason(change, reason):
    raw = _with(wire.encode_message(_message(), "marginal"), change)
    with pytest.raises(WireError) as exc:
        wire.decode_message(raw, EXPECT)
    assert exc.value.reason == reason


def test_indefinite_information_is_rejected():
    m = _message()
    bad = InfoGaussian(m.gaussian.var_ids, -m.gaussian.info, m.gaussian.eta, 2)
    with pytest.raises(WireError, match="indefinite"):
        wire.decode_message(wire.encode_message(Message(2, 3, 1, bad), "marginal"), EXPECT)
    zero = InfoGaussian((3,), np.zeros((2, 2)), np.zeros(2), 2)
    raw = wire.encode_message(Message(2, 3, 1, zero), "gabp_online")
    ok = wire.decode_message(raw, Expect("gabp_online", 2, 3, 2, 8, (3,), semidefinite=True))
    assert np.all(ok.gaussian.info == 0)
    with pytest.raises(WireError, match="indefinite"):
        wire.decode_message(raw, Expect("gabp_online", 2, 3, 2, 8, (3,), semidefinite=False))


@pytest.mark.parametrize("raw", [b"", b"\x00\x01\x00\x00", b"garbage" * 3, b"\x00\x01\x00\x00" + b"\xff" * 40])
def test_garbage_bytes_are_malformed(raw):
    with pytest.raises(WireError, match="malformed"):
        wire.decode_message(raw, EXPECT)


@pytest.mark.parametrize(
    "rows, reason",
    [
        ([Measurement(3, 9, 0, np.zeros(2), np.eye(2))], "not_neighbor"),
        ([Measurement(3, 2, 0, np.zeros(2), np.eye(2))] * 2, "duplicate"),
        ([Measurement(3, 2, 0, np.zeros(2), -np.eye(2))], "indefinite"),
        ([Measurement(3, 2, 0, np.zeros(2), np.array([[1.0, 0.5], [0.0, 1.0]]))], "asymmetric"),
        ([Measurement(3, 2, 0, np.array([np.nan, 0.0]), np.eye(2))], "non_finite"),
    ],
)
def test_bad_measurements_are_rejected(rows, reason):
    with pytest.raises(WireError) as exc:
        wire.decode_measurements(wire.encode_measurements(3, 0, rows, 2), REL)
    assert exc.value.reason == reason
    with pytest.raises(WireError, match="sender_mismatch"):
        wire.decode_measurements(wire.encode_measurements(5, 0, [], 2), REL)


def test_topic_names_parse_back():
    ns = "/dmsmd"
    assert topics.parse(ns, topics.marginal(ns, 3, 4)) == topics.TopicRole("marginal", 3, 4)
    assert topics.parse(ns, topics.estimate(ns, 12)) == topics.TopicRole("estimate", 12)
    assert topics.parse(ns, topics.ground_truth(ns)).role == "ground_truth"
    assert topics.parse(ns, "/other/agent_1/estimate") is None
    with pytest.raises(ValueError):
        topics.check_namespace("no_slash")


def test_fast_and_full_checks_agree_on_accepted_messages():
    """decode_message takes a one-comparison path when every field is as expected; the full
    sequence of checks must accept the same message with the same result."""
    for ids in [(1, 2, 3), (2,), (0, 1, 2, 3, 4)]:
        m = _message(step=9, ids=ids)
        raw = wire.encode_message(m, "marginal")
        ex = Expect("marginal", 2, 3, 2, 8, ids)
        _, (header, ids_a, eta, info), _ = wire._sections(raw, wire.MARGINAL_SECTIONS)
        fast = wire._expected_fields(header.tolist(), ids_a, eta, info, ex)
        full = wire._check_fields(header.tolist(), ids_a, eta, info, ex)
        assert fast == full == (9, ids)
        # with no fixed variable list only the full checks run, and accept it too
        loose = Expect("marginal", 2, 3, 2, 8, None)
        assert wire.decode_message(raw, loose).gaussian.var_ids == ids


def test_sections_that_do_not_fit_the_header_are_malformed_not_an_exception():
    raw = wire.encode_message(_message(), "marginal")
    f = cdr.decode(raw)
    dims = list(f.dims)
    # header and variable ids as expected, but one number moved from information to eta
    dims[2] = (dims[2][0], dims[2][1] + 1, dims[2][2] + 1)
    dims[3] = (dims[3][0], dims[3][1] - 1, dims[3][2] - 1)
    with pytest.raises(WireError) as err:
        wire.decode_message(cdr.encode(dims, f.data), EXPECT)
    assert err.value.reason == "malformed"


def test_a_noise_covariance_is_checked_even_after_a_valid_one_was_seen():
    good = [Measurement(3, 2, 7, np.array([1.0, -2.0]), np.array([[2.0, 0.3], [0.3, 1.0]]))]
    assert wire.decode_measurements(wire.encode_measurements(3, 7, good, 2), REL).rows[0].target == 2
    bad = [Measurement(3, 2, 8, np.array([1.0, -2.0]), np.array([[2.0, 0.3], [0.3, -1.0]]))]
    with pytest.raises(WireError) as err:
        wire.decode_measurements(wire.encode_measurements(3, 8, bad, 2), REL)
    assert err.value.reason == "indefinite"
    again = wire.decode_measurements(wire.encode_measurements(3, 9, good, 2), REL)
    assert not again.rows[0].noise_cov.flags.writeable  # validated once, shared read-only
    np.testing.assert_array_equal(again.rows[0].noise_cov, good[0].noise_cov)


EXPECT_ROUNDS = Expect("marginal", 2, 3, 2, 8, (1, 2, 3), rounds=3)


def test_messages_of_rounds_carry_the_round_in_layout_version_2():
    m = Message(2, 3, 4, _message().gaussian, round=2)
    raw = wire.encode_message(m, "marginal", rounds=3)
    fields = cdr.decode(raw)
    assert fields.dims[0] == ("header", 8, 8) and fields.data[0] == wire.ROUNDS_VERSION and fields.data[5] == 2
    assert len(raw) == EXPECT_ROUNDS.max_bytes == len(wire.encode_message(m, "marginal")) + 8
    back = wire.decode_message(raw, EXPECT_ROUNDS)
    assert (back.step, back.round) == (4, 2)
    np.testing.assert_array_equal(back.gaussian.info, m.gaussian.info)
    # one round: the version-1 bytes of before, round 0
    assert wire.decode_message(wire.encode_message(m, "marginal"), EXPECT).round == 0


@pytest.mark.parametrize("index, value, reason", [(5, 3.0, "round"), (5, 1.5, "malformed"), (5, -1.0, "malformed"),
                                                  (0, 1.0, "version"), (6, 3.0, "dimension")])
def test_a_bad_round_field_is_rejected(index, value, reason):
    raw = _with(wire.encode_message(Message(2, 3, 4, _message().gaussian, round=1), "marginal", rounds=3),
                _set(index, value))
    with pytest.raises(WireError) as exc:
        wire.decode_message(raw, EXPECT_ROUNDS)
    assert exc.value.reason == reason


def test_a_sender_with_another_number_of_rounds_is_a_version_mismatch():
    m = _message()
    with pytest.raises(WireError) as exc:
        wire.decode_message(wire.encode_message(m, "marginal"), EXPECT_ROUNDS)
    assert exc.value.reason == "version"
    with pytest.raises(WireError) as exc:
        wire.decode_message(wire.encode_message(m, "marginal", rounds=2), EXPECT)
    assert exc.value.reason == "version"


def _with_padding_byte(raw: bytes, dims: tuple, count: int) -> bytes:
    """The same message with its zero padding before the data made nonzero (CDR ignores padding)."""
    prefix = cdr.data_prefix(dims, count)
    assert prefix.endswith(b"\x00\x00\x00\x00")  # this layout pads the data to 8 bytes
    return raw[: len(prefix) - 1] + b"\x07" + raw[len(prefix):]


def test_the_byte_comparison_path_decodes_what_the_parse_decodes():
    """A message whose bytes before the data are exactly the encoder's is read without a parse; the
    same message with nonzero padding (another encoder) is parsed, and decodes the same."""
    m = _message()
    raw = wire.encode_message(m, "marginal")
    f = cdr.decode(raw)
    assert cdr.data_if_prefixed(raw, f.dims, len(f.data)) is not None
    other = _with_padding_byte(raw, f.dims, len(f.data))
    assert cdr.data_if_prefixed(other, f.dims, len(f.data)) is None
    a, b = wire.decode_message(raw, EXPECT), wire.decode_message(other, EXPECT)
    assert (a.step, a.gaussian.var_ids) == (b.step, b.gaussian.var_ids)
    np.testing.assert_array_equal(a.gaussian.info, b.gaussian.info)
    np.testing.assert_array_equal(a.gaussian.eta, b.gaussian.eta)
    assert cdr.data_if_prefixed(raw + b"\x00" * 8, f.dims, len(f.data)) is None  # one number too many


def test_nearly_symmetric_information_is_accepted_symmetrized_and_exactly_symmetric_as_sent():
    m = _message()
    info = m.gaussian.info.copy()
    info[0, 1] += 1e-12 * np.abs(info).max()  # within the tolerance, not bit-equal to its mirror
    g = InfoGaussian(m.gaussian.var_ids, info, m.gaussian.eta, 2)
    back = wire.decode_message(wire.encode_message(Message(2, 3, 4, g), "marginal"), EXPECT)
    np.testing.assert_array_equal(back.gaussian.info, back.gaussian.info.T)
    assert back.gaussian.info[0, 1] == 0.5 * (info[0, 1] + info[1, 0])
    exact = wire.decode_message(wire.encode_message(m, "marginal"), EXPECT)
    np.testing.assert_array_equal(exact.gaussian.info, m.gaussian.info)


@pytest.mark.parametrize("bad, reason", [(np.nan, "non_finite"), (np.inf, "non_finite"),
                                         (2 * wire.MAX_RELATIVE, "measurement_limits")])
def test_a_bad_measurement_after_accepted_ones_is_rejected(bad, reason):
    """Once the rows of an edge are known, only the measurements are checked on the fast path: a
    NaN, an infinity or a value above the limit there still takes the full checks and is rejected."""
    expect = wire.MeasurementExpect(3, {2: "relative", 4: "relative"}, 2, 2)
    rows = [Measurement(3, 2, 5, np.array([1.0, -2.0]), np.eye(2)), Measurement(3, 4, 5, np.zeros(2), 2 * np.eye(2))]
    for step in (5, 6):  # the second decode takes the fast path
        batch = wire.decode_measurements(wire.encode_measurements(3, step, rows, 2), expect)
        assert batch.step == step and [r.target for r in batch.rows] == [2, 4]
    assert expect.__dict__.get("_known")
    hostile = [rows[0], Measurement(3, 4, 7, np.array([0.0, bad]), 2 * np.eye(2))]
    with pytest.raises(WireError) as err:
        wire.decode_measurements(wire.encode_measurements(3, 7, hostile, 2), expect)
    assert err.value.reason == reason


def test_a_decoded_message_shares_no_memory_with_a_message_object_of_the_caller():
    """From bytes the information is a read-only view of them; from a Float64MultiArray object
    (which the caller may change afterwards) a copy."""
    raw = wire.encode_message(_message(), "marginal")
    from_bytes = wire.decode_message(raw, EXPECT).gaussian.info
    assert not from_bytes.flags.writeable
    obj = wire.to_message(raw)
    got = wire.decode_message(obj, EXPECT).gaussian
    before = got.info.copy()
    obj.data[len(obj.data) - 1] += 1.0  # the caller changes its message afterwards
    np.testing.assert_array_equal(got.info, before)


@pytest.mark.parametrize("rounds", [1, 2, 3])
@pytest.mark.parametrize("d", [1, 2, 3])
def test_bytes_per_message_are_defined_once_and_are_the_encoded_lengths(d, rounds):
    """core/wire_size.py (which the batch simulators and reports count with) gives the lengths of the bytes
    the nodes publish, which are rclpy's serialized lengths, for every number of variables."""
    from dmsmd_ros.core.diagonal import DiagGaussian
    from dmsmd_ros.core.wire_size import float64_multiarray_bytes, map_marginal_bytes, marginal_bytes
    from dmsmd_ros.mapping.algorithms.base import MapMessage
    from dmsmd_ros.ros.interfaces import map_wire

    rng = np.random.default_rng(d + 10 * rounds)
    for k in range(1, 6):
        kd = k * d
        a = rng.normal(size=(kd, kd))
        m = Message(0, 1, 7, InfoGaussian(tuple(range(k)), a @ a.T + kd * np.eye(kd), rng.normal(size=kd), d),
                    round=rounds - 1)
        raw = wire.encode_message(m, "marginal", rounds)
        assert len(raw) == marginal_bytes(k, d, rounds) == m.wire_bytes(rounds) == wire.marginal_size(k, d, rounds)
        assert len(serialize_message(deserialize_message(raw, wire.Float64MultiArray))) == len(raw)
    for k in range(0, 7):
        g = DiagGaussian(np.arange(k), rng.normal(size=k), np.ones(k))
        assert len(map_wire.encode_map_marginal(MapMessage(0, 1, 3, g))) == map_marginal_bytes(k)
    # any labels (their lengths move the padding) and sizes: the generic count is cdr.encode's length
    for labels in (("a",), ("ab", "abc"), ("header", "information", "x"), ("abcd", "abcdefg", "abcdefgh", "q")):
        sizes = tuple(int(s) for s in rng.integers(0, 9, size=len(labels)))
        dims = tuple((lab, s, s) for lab, s in zip(labels, sizes, strict=True))
        assert len(cdr.encode(dims, np.zeros(sum(sizes)))) == float64_multiarray_bytes(tuple(zip(labels, sizes)))
