"""The core's ParameterSpec tables as ROS parameters.

``declare_specs`` declares every spec with a ParameterDescriptor (description, FloatingPointRange/IntegerRange from
minimum/maximum with step 0, read_only, the choices as additional_constraints); ``read_specs`` reads them back into
the dict shape the core builders (``law_from_parameters``, ``reference_from_parameters``, ...) take, checked by the
same ``ParameterSpec.check`` the offline runner uses; ``candidate_values`` is the dict a parameter change would give,
for the nodes' on-set validation.
"""

import sys

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.parameter import Parameter

from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.parameters import apply_joints_alias

_INT_MIN, _INT_MAX = -(2**63), 2**63 - 1


def descriptor_for(spec) -> ParameterDescriptor:
    """ParameterDescriptor of one ParameterSpec."""
    descriptor = ParameterDescriptor(name=spec.name, description=spec.description, read_only=spec.read_only)
    if spec.choices:
        descriptor.additional_constraints = f"one of: {', '.join(spec.choices)}"
    scalar = spec.default
    if spec.minimum is not None or spec.maximum is not None:
        if isinstance(scalar, bool) or not isinstance(scalar, (int, float)):
            # Ranges exist for integer and double parameters only; arrays are range-checked by spec.check.
            descriptor.additional_constraints = _join(descriptor.additional_constraints, _bounds_text(spec))
        elif isinstance(scalar, int):
            descriptor.integer_range = [IntegerRange(
                from_value=int(spec.minimum) if spec.minimum is not None else _INT_MIN,
                to_value=int(spec.maximum) if spec.maximum is not None else _INT_MAX, step=0)]
        else:
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=float(spec.minimum) if spec.minimum is not None else -sys.float_info.max,
                to_value=float(spec.maximum) if spec.maximum is not None else sys.float_info.max, step=0.0)]
    return descriptor


def _bounds_text(spec) -> str:
    low = f'{spec.minimum:g}' if spec.minimum is not None else '-inf'
    high = f'{spec.maximum:g}' if spec.maximum is not None else 'inf'
    return f'each entry in [{low}, {high}]'


def _join(first: str, second: str) -> str:
    return f'{first}; {second}' if first else second


def declare_specs(node, specs) -> None:
    """Declare every spec on ``node`` (values from the node's parameter overrides, e.g. --params-file, else the
    spec's default). rclpy raises on an override of the wrong type or outside the range."""
    node.declare_parameters('', [(spec.name, spec.default, descriptor_for(spec)) for spec in specs])


def _plain(value):
    """ROS array values (array.array, tuple) -> list; scalars unchanged."""
    if isinstance(value, (str, bytes, bool, int, float)) or value is None:
        return value
    return list(value)


def read_specs(node, specs) -> dict:
    """{name: value} of the declared specs, checked with ``ParameterSpec.check`` (raises ConfigurationError)."""
    return apply_joints_alias({spec.name: spec.check(_plain(node.get_parameter(spec.name).value))
                               for spec in specs})


def candidate_values(current: dict, specs, parameters) -> dict:
    """``current`` updated with those of ``parameters`` (rclpy Parameter list) that ``specs`` declare, each checked;
    other names (use_sim_time, ...) are left to whoever declared them. Raises ConfigurationError."""
    by_name = {spec.name: spec for spec in specs}
    candidate = dict(current)
    for parameter in parameters:
        spec = by_name.get(parameter.name)
        if spec is None:
            continue
        if parameter.type_ == Parameter.Type.NOT_SET:
            raise ConfigurationError(f'parameter {parameter.name} cannot be undeclared')
        candidate[spec.name] = spec.check(_plain(parameter.value))
    return candidate
