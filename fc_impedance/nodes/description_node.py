"""``description``: publishes the arm's URDF on /robot_description (std_msgs/String), latched.

QoS: reliable, transient local, depth 1, as robot_state_publisher publishes it in Jazzy and as RViz's RobotModel
display (Description Source: Topic, Durability Policy: Transient Local) and other consumers expect: a subscriber
that joins later still gets the description. It is published once, at start-up.

The URDF is ``urdf_path`` (read-only); empty (the default) means the package's own ``two_link_arm.urdf``: the
installed ``share/fc_impedance/urdf/two_link_arm.urdf`` (ament index), else the source tree's ``urdf/`` (pip -e).

TF is not this node's job: on a Jazzy install robot_state_publisher publishes /tf and /tf_static from /joint_states
and its ``robot_description`` parameter, and republishes /robot_description itself (same QoS). With
robot_state_publisher running this node is not needed; it is for graphs without it (README: "Visualisation in
RViz").
"""

from pathlib import Path

from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.urdf_model import robot_element
from fc_impedance.nodes import run_node
from fc_impedance.nodes.diagnostics import OK, DiagnosticsPublisher

PACKAGE = 'fc_impedance'
ROBOT_DESCRIPTION_TOPIC = '/robot_description'
#: What robot_state_publisher uses in Jazzy (rclcpp::QoS(1).transient_local(), reliable by default).
ROBOT_DESCRIPTION_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                   durability=DurabilityPolicy.TRANSIENT_LOCAL)
URDF_FILE = 'two_link_arm.urdf'
#: What an empty ``urdf_path`` means, for the parameter descriptions.
URDF_PATH_DEFAULT = ("empty: the package's urdf/two_link_arm.urdf (installed share/fc_impedance/urdf, else the "
                     'source tree)')


def package_file(kind: str, name: str) -> Path:
    """``share/fc_impedance/<kind>/<name>`` of the installed package (colcon), else ``<kind>/<name>`` of the source
    tree (pip -e), as fc_impedance.tools.cli.default_config_dir finds config/."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
        try:
            installed = Path(get_package_share_directory(PACKAGE)) / kind / name
            if installed.is_file():
                return installed
        except (PackageNotFoundError, OSError):  # not installed by colcon, or no AMENT_PREFIX_PATH at all
            pass
    except ImportError:
        pass
    return Path(__file__).resolve().parents[2] / kind / name


def default_urdf_path() -> Path:
    """The package's own URDF: the paper's arm and wall."""
    return package_file('urdf', URDF_FILE)


def resolve_urdf_path(value: str) -> Path:
    """The file a ``urdf_path`` parameter names ('' = the package's URDF)."""
    return Path(value) if value else default_urdf_path()


def read_urdf(path) -> str:
    """The text of the URDF at ``path``; ConfigurationError unless it is readable, well-formed XML with <robot>."""
    path = Path(path)
    try:
        text = path.read_text(encoding='utf-8')
    except OSError as error:
        raise ConfigurationError(f'cannot read URDF {path}: {error.strerror}; set urdf_path to a readable file') \
            from None
    except UnicodeDecodeError:
        raise ConfigurationError(f'URDF {path} is not UTF-8 text') from None
    robot_element(text, f'URDF {path}')
    return text


class DescriptionNode(Node):
    """Publishes the URDF text once on /robot_description (latched)."""

    def __init__(self, node_name: str = 'description', **kwargs):
        super().__init__(node_name, **kwargs)
        self.declare_parameter('urdf_path', '', ParameterDescriptor(
            description=f'URDF file to publish; {URDF_PATH_DEFAULT}', read_only=True,
            type=ParameterType.PARAMETER_STRING))
        self.urdf_path = resolve_urdf_path(self.get_parameter('urdf_path').value)
        try:
            self.urdf = read_urdf(self.urdf_path)
        except ConfigurationError:
            self.destroy_node()
            raise
        self._publisher = self.create_publisher(String, ROBOT_DESCRIPTION_TOPIC, ROBOT_DESCRIPTION_QOS)
        self._publisher.publish(String(data=self.urdf))
        self.diagnostics = DiagnosticsPublisher(
            self, 'fc_impedance', lambda: (OK, f'publishing {self.urdf_path}', {'urdf_bytes': len(self.urdf)}))
        self.get_logger().info(f'publishing {self.urdf_path} on {ROBOT_DESCRIPTION_TOPIC} (transient local)')


def main(args=None) -> int:
    return run_node(DescriptionNode, 'description', 'Publishes the URDF on /robot_description (latched).', args,
                    freeze_gc=False)


if __name__ == '__main__':
    raise SystemExit(main())
