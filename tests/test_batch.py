"""The batch API: input order, and the same bytes whatever the number of workers."""

import suffusion as sf
from suffusion.batch import run_batch


def _progs():
    out = []
    for i, q in enumerate((150.0, 300.0, 450.0, 5000.0)):
        out.append(
            sf.Programme.from_dict(
                {
                    "material": {"preset": "hicher2013_table1"},
                    "initial": {"p_kPa": 300, "e": 0.3 + 0.05 * (i % 2)},
                    "steps": [
                        {"kind": "drained_triaxial", "until": {"q_kPa": q}},
                        {"kind": "erosion", "until": {"fe": 0.04}},
                    ],
                }
            )
        )
    return out


def test_batch_same_bytes_for_one_and_all_workers():
    progs = _progs()
    one = run_batch(progs, workers=1)
    two = run_batch(progs, workers=2)
    assert [r.to_csv_text() for r in one] == [r.to_csv_text() for r in two]
    assert [r.status for r in one] == ["completed", "completed", "completed", "plastic_limit"]
    # and the same as running each alone
    assert one[1].to_csv_text() == sf.run(progs[1]).to_csv_text()
