"""The fault injector's logic (fc_impedance.core.faults), without ROS: what is forwarded, when a step needs a hold,
determinism per seed, and that every corruption is one the controller's strict reader refuses."""

import math
import re

import pytest
from sensor_msgs.msg import JointState

from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.faults import (
    FAULT_INJECTOR_SPECS,
    STAMP_JUMP_NS,
    STATE_CORRUPTIONS,
    FaultConfig,
    FaultInjector,
    StateSample,
    WrenchSample,
    fault_config_from_parameters,
)
from fc_impedance.core.parameters import resolve_parameters
from fc_impedance.nodes.fault_injector_node import state_message
from fc_impedance.nodes.wire import InvalidMessageError, JointStateCodec

MS = 1_000_000
NAMES = ('joint1', 'joint2')


def state(k, q=(0.1, 0.2)):
    return StateSample(k * MS, NAMES, q, (0.0, 0.0), (float(k), -float(k)))


def run(config, steps=20, kind='joint_states'):
    injector = FaultInjector(config, kind)
    outputs = [injector.push(state(k) if kind == 'joint_states' else WrenchSample(k * MS, (1.0, 0.0, 0.0)))
               for k in range(steps)]
    return injector, outputs


def stamps(output):
    return [sample.ns // MS for sample in output.emit]


def test_without_faults_everything_passes_unchanged():
    injector, outputs = run(FaultConfig())
    assert [stamps(o) for o in outputs] == [[k] for k in range(20)]
    assert not any(o.hold for o in outputs) and outputs[3].emit[0] == state(3)
    assert injector.counts['forwarded'] == injector.counts['received'] == 20


def test_delay_forwards_the_state_of_k_minus_d_with_its_own_stamp_and_holds_the_first_d_steps():
    _, outputs = run(FaultConfig(delay_steps=2))
    assert [o.hold for o in outputs[:3]] == [True, True, False]
    assert [stamps(o) for o in outputs[2:6]] == [[0], [1], [2], [3]]


def test_delay_window_flushes_stale_states_when_it_ends():
    injector, outputs = run(FaultConfig(delay_steps=3, start_s=0.005, end_s=0.010))
    assert [stamps(o) for o in outputs[:5]] == [[0], [1], [2], [3], [4]]
    assert [o.hold for o in outputs[5:8]] == [True] * 3
    assert stamps(outputs[8]) == [5] and stamps(outputs[9]) == [6]
    assert stamps(outputs[10]) == [10] and injector.counts['flushed'] == 3  # 7, 8, 9 were stale: dropped


def test_drop_rate_is_met_and_each_drop_is_a_hold():
    injector, outputs = run(FaultConfig(drop_rate=0.1, seed=3), steps=5000)
    dropped = injector.counts['dropped']
    assert 400 < dropped < 600
    assert sum(o.hold for o in outputs) == dropped == sum(not o.emit for o in outputs)


def test_the_same_seed_gives_the_same_faults_and_rates_do_not_disturb_each_other():
    first = [stamps(o) for o in run(FaultConfig(drop_rate=0.2, seed=7))[1]]
    assert first == [stamps(o) for o in run(FaultConfig(drop_rate=0.2, seed=7))[1]]
    assert first != [stamps(o) for o in run(FaultConfig(drop_rate=0.2, seed=8))[1]]
    with_duplicates = [stamps(o) for o in run(FaultConfig(drop_rate=0.2, duplicate_rate=0.3, seed=7))[1]]
    assert [not s for s in first] == [not s for s in with_duplicates]  # the same steps dropped


def test_duplicate_and_reorder():
    _, outputs = run(FaultConfig(duplicate_rate=1.0))
    assert all(stamps(o) == [k, k] and not o.hold for k, o in enumerate(outputs))
    injector, outputs = run(FaultConfig(reorder_rate=0.3, seed=1), steps=200)
    assert injector.counts['reordered'] > 20
    for k, output in enumerate(outputs):
        if output.hold:  # held back: the next step sends the newer one first, then this one
            assert not output.emit and stamps(outputs[k + 1]) == [k + 1, k]


def test_noise_moves_the_positions_only():
    _, outputs = run(FaultConfig(noise_std=0.01, seed=2), steps=2000)
    deviations = [o.emit[0].position[0] - 0.1 for o in outputs]
    mean = sum(deviations) / len(deviations)
    std = math.sqrt(sum((d - mean) ** 2 for d in deviations) / len(deviations))
    assert abs(mean) < 1e-3 and std == pytest.approx(0.01, rel=0.1)
    assert all(o.emit[0].velocity == (0.0, 0.0) and o.emit[0].ns == k * MS for k, o in enumerate(outputs))


@pytest.mark.parametrize('corruption', STATE_CORRUPTIONS)
def test_every_corruption_is_refused_by_the_controllers_reader(corruption):
    injector, outputs = run(FaultConfig(corrupt_rate=1.0, corruptions=(corruption,), start_s=0.005), steps=8)
    bad = outputs[6]
    assert bad.hold and injector.corrupted_kinds[corruption] >= 1
    (sample,) = bad.emit
    reader = JointStateCodec(NAMES)
    message = state_message(sample)
    if corruption in ('stamp_back', 'stamp_jump'):  # well formed, refused by the controller for its stamp
        assert reader.read_message(message)[0] == sample.ns
        assert sample.ns < 4 * MS if corruption == 'stamp_back' else sample.ns == 6 * MS + STAMP_JUMP_NS
        assert sample.ns != 0  # never t = 0 (refused as any older stamp: episodes begin only through ~/reset)
    else:
        with pytest.raises(InvalidMessageError) as info:
            reader.read_message(message)
        assert info.value.kind == {'nan': 'non_finite', 'inf': 'non_finite', 'length': 'length',
                                   'names': 'partial'}[corruption]  # an unknown joint in place of one of ours


def test_wrench_corruption_and_noise():
    _, outputs = run(FaultConfig(corrupt_rate=1.0, corruptions=('nan',)), kind='wrench')
    assert all(math.isnan(o.emit[0].force[0]) and o.hold for o in outputs)
    with pytest.raises(ConfigurationError, match='unknown corruption'):
        FaultInjector(FaultConfig(corrupt_rate=0.5, corruptions=('names',)), 'wrench')


def test_a_repeated_stamp_repeats_the_decision():
    injector = FaultInjector(FaultConfig(delay_steps=1))
    first = injector.push(state(0))
    again = injector.push(state(0))  # the simulator's start-up re-send
    assert first.hold and again.hold and again.repeat and injector.counts['received'] == 1
    assert stamps(injector.push(state(1))) == [0]


@pytest.mark.parametrize('kwargs, message', [
    ({'drop_rate': 1.5}, 'probability'),
    ({'delay_steps': -1}, 'delay_steps'),
    ({'noise_std': -0.1}, 'noise_std'),
    ({'start_s': 2.0, 'end_s': 1.0}, 'after start_s'),
    ({'corrupt_rate': 0.1, 'corruptions': ()}, 'at least one kind'),
])
def test_bad_configurations_are_refused_with_the_reason(kwargs, message):
    with pytest.raises(ConfigurationError, match=message):
        FaultConfig(**kwargs)


def test_parameters_give_the_config():
    params = resolve_parameters(FAULT_INJECTOR_SPECS, {'drop_rate': 0.1, 'delay_steps': 2, 'end_s': 0.0},
                                'fault_injector')
    config = fault_config_from_parameters(params)
    assert config.drop_rate == 0.1 and config.delay_steps == 2 and config.end_s is None
    with pytest.raises(ConfigurationError, match='one of'):
        resolve_parameters(FAULT_INJECTOR_SPECS, {'corruptions': ['bitflip']}, 'fault_injector')


def test_the_strict_reader_refuses_what_the_loop_cannot_use():
    reader = JointStateCodec(NAMES, allow_extra_joints=False)

    def message(names=NAMES, position=(0.1, 0.2), velocity=(0.0, 0.0)):
        return JointState(name=list(names), position=list(position), velocity=list(velocity))
    assert reader.read_message(message(names=('joint2', 'joint1')))[1] == (0.2, 0.1)  # by name
    for msg, kind, text in [
        (message(names=('joint1',), position=(0.1,), velocity=(0.0,)), 'partial', 'only some of the joints: joint2'),
        (message(names=('gripper',), position=(0.1,), velocity=(0.0,)), 'foreign', 'none of joint1, joint2'),
        (message(names=('joint1', 'joint2', 'joint1'), position=(0, 0, 0), velocity=(0, 0, 0)), 'names',
         'repeat joint1'),
        (message(names=('joint1', 'joint2', 'joint3'), position=(0, 0, 0), velocity=(0, 0, 0)), 'names',
         'unknown joint(s) joint3'),
        (message(position=(0.1,)), 'length', '1 positions'),
        (message(velocity=(0.0, 0.0, 0.0)), 'length', '3 velocities'),
        (message(velocity=(0.0, math.inf)), 'non_finite', 'non-finite'),
    ]:
        with pytest.raises(InvalidMessageError, match=re.escape(text)) as info:
            reader.read_message(msg)
        assert info.value.kind == kind
    reader.allow_extra_joints = True
    assert reader.read_message(message(names=('joint1', 'joint2', 'joint3'), position=(0.1, 0.2, 9.0),
                                       velocity=(0, 0, 0)))[1] == (0.1, 0.2)
