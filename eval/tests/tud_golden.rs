//! TUD-Campus and TUD-Stadtmitte (from the motmetrics 1.4.0 wheel) against the values TrackEval
//! gives on them (BENCHMARK=MOT15, no preprocessing) and, for OSPA(2), the JRDB toolkit.

use std::path::{Path, PathBuf};

use omnitrack_eval::{Format, Options, Summary, evaluate_dirs};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/tud")
}

fn close(name: &str, got: f64, want: f64) {
    assert!((got - want).abs() < 1e-6, "{name}: {got} != {want}");
}

struct Golden {
    idf1: f64,
    idp: f64,
    idr: f64,
    mota: f64,
    motp: f64,
    counts: [u64; 7], // IDSW, Frag, MT, PT, ML, FP, FN
    ospa: f64,
}

fn check(s: &Summary, g: &Golden) {
    close("IDF1", s.idf1, g.idf1);
    close("IDP", s.idp, g.idp);
    close("IDR", s.idr, g.idr);
    close("MOTA", s.mota, g.mota);
    close("MOTP", s.motp, g.motp);
    close("OSPA", s.ospa, g.ospa);
    assert_eq!(
        [s.idsw, s.frag, s.mt, s.pt, s.ml, s.clr_fp, s.clr_fn],
        g.counts
    );
}

#[test]
fn tud_sequences_match_trackeval_and_jrdb_toolkit() {
    let opts = Options {
        format: Format::Mot,
        preproc: None,
        seqs: vec![],
        threads: 2,
    };
    let ev = evaluate_dirs(&fixtures().join("gt"), &fixtures().join("pred"), &opts).unwrap();
    assert_eq!(
        ev.sequences
            .iter()
            .map(|(n, _)| n.as_str())
            .collect::<Vec<_>>(),
        ["TUD-Campus", "TUD-Stadtmitte"]
    );
    let campus = ev.sequences[0].1.summary();
    let stadt = ev.sequences[1].1.summary();
    let all = ev.combined.summary();

    check(
        &campus,
        &Golden {
            idf1: 0.557659,
            idp: 0.729730,
            idr: 0.451253,
            mota: 0.526462,
            motp: 0.722799,
            counts: [7, 7, 1, 6, 1, 13, 150],
            ospa: 0.780124,
        },
    );
    check(
        &stadt,
        &Golden {
            idf1: 0.644619,
            idp: 0.819760,
            idr: 0.531142,
            mota: 0.564014,
            motp: 0.654096,
            counts: [7, 6, 5, 4, 1, 45, 452],
            ospa: 0.675074,
        },
    );
    check(
        &all,
        &Golden {
            idf1: 0.624296,
            idp: 0.799176,
            idr: 0.512211,
            mota: 0.555116,
            motp: 0.669823,
            counts: [14, 13, 6, 10, 2, 58, 602],
            ospa: 0.727599,
        },
    );

    for (name, got, want) in [
        ("Campus HOTA", campus.hota, 0.3913974378),
        ("Campus DetA", campus.det_a, 0.4180470301),
        ("Campus AssA", campus.ass_a, 0.3691206812),
        ("Campus LocA", campus.loc_a, 0.7700522270),
        ("Campus DetRe", campus.det_re, 0.4415774813),
        ("Campus DetPr", campus.det_pr, 0.7140825036),
        ("Campus AssRe", campus.ass_re, 0.3832249139),
        ("Campus AssPr", campus.ass_pr, 0.7540497766),
        ("Stadtmitte HOTA", stadt.hota, 0.3978490170),
        ("Stadtmitte DetA", stadt.det_a, 0.3922675724),
        ("Stadtmitte AssA", stadt.ass_a, 0.4088407518),
        ("Stadtmitte LocA", stadt.loc_a, 0.7375211772),
        ("Combined HOTA", all.hota, 0.3999570913),
        ("Combined DetA", all.det_a, 0.3976832912),
        ("Combined AssA", all.ass_a, 0.4124495298),
        ("Combined LocA", all.loc_a, 0.7324802581),
        ("Combined HOTA(0)", ev.combined.hota.hota()[0], 0.611329),
    ] {
        close(name, got, want);
    }
    // The combined HOTA is not the mean of the per-sequence values.
    assert!((all.hota - 0.5 * (campus.hota + stadt.hota)).abs() > 1e-4);
}
