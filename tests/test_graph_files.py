"""sim_real_rig.yaml rehearses real_rig.yaml: the same nodes with the same parameter files and
parameters, but for the world's nodes and the parameters that bind the world (where frames,
captures and board pictures come from, where the calibration goes)."""

from osf_bringup.graph import GraphFile

from ros_harness import REPO

GRAPHS = REPO / "src" / "osf_bringup" / "graphs"
WORLD_NODES = {"bridge"}                  # the simulator: cameras, table and the arm's control
WORLD_PARAMETERS = {                      # node: the parameters that say where the world is
    "calibrator": {"image_folder", "output_file"},
    "camera_ingest": {"source", "opencv_sources", "background_dir"},
    "estimator": {"background_dir", "background_topic"},
}


def nodes(name: str) -> dict:
    return {n.name: n for n in GraphFile.load(GRAPHS / name).nodes}


def test_the_simulated_real_rig_differs_from_the_real_rig_only_in_the_world():
    real, sim = nodes("real_rig.yaml"), nodes("sim_real_rig.yaml")
    assert set(sim) - WORLD_NODES == set(real), "the same nodes besides the simulator's"
    for name, node in real.items():
        twin = sim[name]
        assert (twin.package, twin.executable, twin.params_files, twin.remaps,
                twin.respawn) == (node.package, node.executable, node.params_files,
                                  node.remaps, node.respawn), name
        world = WORLD_PARAMETERS.get(name, set())
        keys = (set(node.parameters) | set(twin.parameters)) - world
        assert {k: node.parameters.get(k) for k in keys} == \
            {k: twin.parameters.get(k) for k in keys}, f"{name}'s parameters drift"


def test_the_simulated_board_lies_where_the_calibrator_expects_it():
    """The bridge's board picture and pose are the calibrator's default board (the printed
    calib/charuco_board.png, at board.table_from_board)."""
    import cv2
    import numpy as np
    import yaml

    from osf_perception.calibration.board import CharucoTarget
    from osf_sim_bridge.nodes.pybullet_bridge import BridgeSettings

    calibrator = yaml.safe_load((REPO / "src/osf_perception/config/calibrator.yaml").read_text())
    board = calibrator["/calibrator"]["ros__parameters"]
    target = CharucoTarget(board["board.squares_x"], board["board.squares_y"],
                           board["board.square"], board["board.marker"],
                           board["board.dictionary"], tuple(board["board.table_from_board"]))
    printed = cv2.cvtColor(cv2.imread(str(REPO / "calib/charuco_board.png")), cv2.COLOR_BGR2RGB)
    np.testing.assert_array_equal(printed, target.image())
    bridge = BridgeSettings()
    np.testing.assert_allclose(bridge.board_size, target.size)
    np.testing.assert_allclose(bridge.board_pose, target.table_from_board)
