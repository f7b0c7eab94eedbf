use super::*;

fn chart() -> LineChart {
    LineChart {
        title: "Return vs steps".into(),
        x_label: "env steps".into(),
        y_label: "return".into(),
        caption: "Mean of 3 seeds; band min-max.".into(),
        series: vec![
            Series {
                name: "flat".into(),
                x: vec![0.0, 500_000.0, 1_000_000.0],
                mean: vec![0.5, 0.5, 0.5],
                lo: vec![0.2, 0.2, 0.2],
                hi: vec![0.8, 0.8, 0.8],
            },
            Series {
                name: "rising".into(),
                x: vec![0.0, 500_000.0, 1_000_000.0],
                mean: vec![0.0, 0.5, 1.0],
                lo: vec![0.0, 0.3, 0.9],
                hi: vec![0.1, 0.7, 1.0],
            },
        ],
        y_range: Some((0.0, 1.0)),
        h_lines: vec![(0.8, "80 %".into())],
        ..LineChart::default()
    }
}

#[test]
fn tick_labels_read_as_people_write_them() {
    assert_eq!(tick_label(200_000.0, 200_000.0), "200k");
    assert_eq!(tick_label(1_000_000.0, 200_000.0), "1M");
    assert_eq!(tick_label(1_250_000.0, 250_000.0), "1.25M");
    assert_eq!(tick_label(2_500.0, 500.0), "2.5k");
    assert_eq!(tick_label(500.0, 500.0), "500");
    assert_eq!(tick_label(0.25, 0.25), "0.25");
    assert_eq!(tick_label(0.5, 0.25), "0.5");
    assert_eq!(tick_label(0.0, 0.25), "0");
    assert_eq!(tick_label(-0.0, 0.1), "0");
    assert_eq!(tick_label(0.3, 0.1), "0.3");
    assert_eq!(tick_label(-1500.0, 500.0), "-1.5k");
    assert_eq!(tick_label(-200.0, 100.0), "-200");
}

#[test]
fn ticks_are_round_and_five_to_eight_per_axis() {
    let (t, s) = nice_ticks(0.0, 1.0, 8);
    assert_eq!((s, t.len()), (0.2, 6));
    let (t, s) = nice_ticks(0.0, 1_000_000.0, 8);
    assert_eq!((s, t.len()), (200_000.0, 6));
    let labels: Vec<String> = t.iter().map(|v| tick_label(*v, s)).collect();
    assert_eq!(labels, ["0", "200k", "400k", "600k", "800k", "1M"]);
    let (t, s) = nice_ticks(-31.0, 2_950.0, 8);
    assert_eq!((s, t[0], *t.last().unwrap()), (500.0, 0.0, 2_500.0));
    for (lo, hi) in [
        (0.0, 1.03),
        (-0.03, 1.03),
        (0.0, 37.0),
        (-412.0, 3_170.0),
        (0.0, 999_000.0),
    ] {
        let (t, _) = nice_ticks(lo, hi, 8);
        assert!((4..=8).contains(&t.len()), "{lo}..{hi}: {t:?}");
    }
}

#[test]
fn png_is_twice_the_nominal_size_and_bands_blend() {
    let dir = tempfile::tempdir().unwrap();
    let [png_path, svg_path] = chart().save(&dir.path().join("fig.png")).unwrap();
    assert!(svg_path.exists());
    let decoder = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(&png_path).unwrap(),
    ));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().expect("frame fits in memory")];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!((info.width, info.height), (1600, 1000));
    assert_eq!(info.color_type, png::ColorType::Rgb);
    // Antialiased text and translucent bands: far more than a palette's worth of colours.
    let colours: std::collections::HashSet<&[u8]> = buf.chunks(3).collect();
    assert!(colours.len() > 200, "{} colours", colours.len());
}

#[test]
fn overlapping_bands_both_show() {
    // Where two bands overlap the picture differs from either band alone: the later band is
    // translucent and never hides the earlier one.
    let band = |name: &str, lo: f64, hi: f64| Series {
        name: name.into(),
        x: vec![0.0, 10.0],
        mean: vec![f64::NAN, f64::NAN],
        lo: vec![lo, lo],
        hi: vec![hi, hi],
    };
    let with = |series: Vec<Series>| LineChart {
        series,
        x_range: Some((0.0, 10.0)),
        y_range: Some((-1.0, 2.0)),
        ..LineChart::default()
    };
    let draw = |c: LineChart| render_rgb(&[c], 1).unwrap().2;
    let nan = f64::NAN;
    // The same chart without bands: what is white there is where only bands can tint.
    let blank = draw(with(vec![band("a", nan, nan), band("b", nan, nan)]));
    let a = draw(with(vec![band("a", 0.0, 1.0), band("b", nan, nan)]));
    let b = draw(with(vec![band("a", nan, nan), band("b", 0.5, 1.5)]));
    let ab = draw(with(vec![band("a", 0.0, 1.0), band("b", 0.5, 1.5)]));
    let px = |img: &[u8], i: usize| [img[3 * i], img[3 * i + 1], img[3 * i + 2]];
    let white = [255u8, 255, 255];
    let both: Vec<usize> = (0..a.len() / 3)
        .filter(|&i| px(&blank, i) == white && px(&a, i) != white && px(&b, i) != white)
        .collect();
    assert!(both.len() > 1000, "{} overlapping pixels", both.len());
    let blended = both
        .iter()
        .filter(|&&i| px(&ab, i) != px(&a, i) && px(&ab, i) != px(&b, i))
        .count();
    assert!(
        blended * 100 >= both.len() * 99,
        "{blended} of {} blended",
        both.len()
    );
}

#[test]
fn svg_parses_and_carries_legend_names_and_tick_labels() {
    let svg = render_svg(&[chart()]).unwrap();
    let doc = roxmltree::Document::parse(&svg).unwrap();
    let texts: Vec<String> = doc
        .descendants()
        .filter(|n| n.has_tag_name("text"))
        .filter_map(|n| n.text().map(|t| t.trim().to_string()))
        .collect();
    for want in [
        "flat",
        "rising",
        "200k",
        "1M",
        "0.2",
        "Return vs steps",
        "return",
        "80 %",
    ] {
        assert!(texts.iter().any(|t| t == want), "no `{want}` in {texts:?}");
    }
    assert!(texts.iter().any(|t| t.starts_with("Mean of 3 seeds")));
    // The y label is the rotated one.
    let rotated = doc
        .descendants()
        .filter(|n| n.has_tag_name("text") && n.text().map(str::trim) == Some("return"))
        .any(|n| {
            n.attribute("transform")
                .is_some_and(|t| t.contains("rotate"))
        });
    assert!(rotated, "the y label is not rotated");
    // Bands are translucent in the SVG as well.
    assert!(svg.contains("opacity=\"0.18\""), "no translucent band");
}

#[test]
fn a_legend_of_long_names_and_many_series_stays_in_the_picture() {
    let mut ch = chart();
    ch.series = (0..12)
        .map(|k| Series {
            name: if k % 4 == 0 {
                format!(
                    "method {k} with a very long name that goes on {}",
                    "and on ".repeat(12)
                )
            } else {
                format!("TD3-context (no adaptation) {k}")
            },
            x: vec![0.0, 1.0],
            mean: vec![0.1 * k as f64, 0.5],
            lo: vec![0.0, 0.4],
            hi: vec![1.0, 0.6],
        })
        .collect();
    ch.caption = "word ".repeat(60);
    let l = ch.layout();
    let (w, h) = (f64::from(ch.width), f64::from(ch.height));
    assert_eq!(l.legend.len(), 12);
    for (k, ((x0, y0, x1, y1), lines)) in l.legend.iter().enumerate() {
        assert!(
            *x0 >= 0.0 && *x1 <= w && *y0 >= l.plot_height && *y1 <= h,
            "entry {k}"
        );
        // The name is all there, only broken into lines.
        assert_eq!(
            lines.join(" "),
            ch.series[k]
                .name
                .split_whitespace()
                .collect::<Vec<_>>()
                .join(" ")
        );
        for (j, (b, _)) in l.legend.iter().enumerate().skip(k + 1) {
            let apart = b.0 >= *x1 || b.2 <= *x0 || b.1 >= *y1 || b.3 <= *y0;
            assert!(apart, "legend entries {k} and {j} overlap");
        }
    }
    let (caption, top) = &l.caption;
    let bottom = top + caption.len() as f64 * CAPTION_SIZE * 1.3;
    assert!(bottom <= h + 1e-9, "caption ends at {bottom} of {h}");
    assert!(render_svg(&[ch]).is_ok());
}

#[test]
fn bad_input_is_named() {
    let mut ch = chart();
    ch.series[0].lo.pop();
    let e = render_svg(&[ch]).unwrap_err().to_string();
    assert!(e.contains("flat"), "{e}");
    let dir = tempfile::tempdir().unwrap();
    let e = save(&[chart()], &dir.path().join("fig.jpg"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("fig.jpg") && e.contains(".svg"), "{e}");
}
