"""vehicle/pose/registry.py: the pose sources in the project's registry, options validated."""
import pytest

from vehicle.pose import PoseSourceError, make


def test_pose_source_options_are_validated_by_their_config_class():
    assert make("udp-pose", port="15001").addr == ("127.0.0.1", 15001)
    with pytest.raises(PoseSourceError, match="'prot'.*takes: host, port"):
        make("udp-pose", prot=1)
    with pytest.raises(PoseSourceError, match="rate_hz"):
        make("sitl-truth", rate_hz="fast")
    with pytest.raises(PoseSourceError, match="takes: no options"):
        make("vehicle", sigma_m=0.1)
