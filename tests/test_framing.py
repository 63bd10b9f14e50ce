"""The framing count: silhouettes the image's edge cuts, and joints outside the image."""

import json

import numpy as np
import pytest

from sma_env.framing import edge_contacts, main


def test_edge_contacts_name_the_edge_each_silhouette_touches():
    silhouettes = np.zeros((5, 6, 4), dtype=np.uint8)
    silhouettes[0, 0, 1] = 255  # the top row
    silhouettes[1, 2, 3] = 255  # the right-hand column
    silhouettes[2, 2:4, 1:3] = 255  # inside
    silhouettes[3, 5, 2] = 255  # the bottom row
    silhouettes[4, 3, 0] = 255  # the left-hand column
    joints = np.full((5, 2, 2), 2.0)
    joints[2, 1] = (3.99, 5.99)  # in the last pixel: inside
    joints[0, 0] = (0.0, 0.0)  # in the first pixel: inside
    contacts = edge_contacts(silhouettes, joints)
    assert contacts["top"].tolist() == [True, False, False, False, False]
    assert contacts["sides"].tolist() == [False, True, False, False, True]
    assert contacts["bottom"].tolist() == [False, False, False, True, False]
    assert contacts["any_edge"].tolist() == [True, True, False, True, True]
    assert not contacts["joint_outside"].any()
    for outside in ((4.0, 1.0), (-0.01, 1.0), (1.0, 6.0), (1.0, -0.01)):  # past each edge
        moved = joints.copy()
        moved[3, 1] = outside
        assert edge_contacts(silhouettes, moved)["joint_outside"].tolist() == [False, False, False, True, False]
    with pytest.raises(ValueError, match=r"joints shaped \(5, K, 2\), got \(3, 2, 2\)"):
        edge_contacts(silhouettes, joints[:3])
    with pytest.raises(ValueError, match=r"silhouettes shaped \(N, H, W\), got \(6, 4\)"):
        edge_contacts(silhouettes[0], joints)
    joints[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="finite joint positions"):
        edge_contacts(silhouettes, joints)


def test_framing_command_counts_the_pairs_it_renders(tmp_path, capsys):
    """Arms raised over the head reach the top of the image; a walk stays inside it."""
    result = main(["wave", "walk", "--views", "4", "--frames-per-clip", "30", "--cache-dir", str(tmp_path)])
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert last == {**result, "seconds": last["seconds"]}
    wave, walk = result["clips"]
    assert (wave["clip"], walk["clip"], wave["pairs"], result["all"]["pairs"]) == ("wave", "walk", 120, 240)
    assert wave["top"] > 0 and walk["any_edge"] == 0
    assert result["all"]["any_edge"] == wave["any_edge"] <= wave["pairs"]
