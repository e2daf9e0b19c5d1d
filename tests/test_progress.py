"""Progress meters: silent by default, labelled tqdm bars on stderr when asked for."""

import rocket_jax as rj


def test_no_progress_meter_shows_nothing(capsys):
    meter = rj.NoProgressMeter()
    assert meter.labelled("anything") is meter
    bar = meter.open(total=3, label="loop")
    bar.update(3)
    bar.close()
    assert capsys.readouterr().err == ""


def test_tqdm_meter_labels_its_bar_with_its_description_else_the_loops(capsys):
    for meter, shown in [
        (rj.TqdmProgressMeter(), "loop"),
        (rj.TqdmProgressMeter("mine"), "mine"),
        (rj.NoProgressMeter().labelled("x"), None),
        (rj.TqdmProgressMeter().labelled("relabelled"), "relabelled"),
    ]:
        for _ in meter.open(range(2), label="loop"):
            pass
        err = capsys.readouterr().err
        assert (shown in err) if shown else err == ""
