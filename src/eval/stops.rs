//! Stops found and missed: the detector's zero-velocity flags against the truth's, stop by
//! stop, for a line a user can read ("12 of 14 stops found, 2 missed, 1 false stop of 0.8 s").

/// What the flags made of the truth's stops.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StopMatch {
    /// Truth stops of at least the minimum length.
    pub stops: usize,
    /// Of those, flagged during at least half their length.
    pub found: usize,
    /// Flagged stretches of at least the minimum false length where the truth moves
    /// throughout, and their total length, s.
    pub false_stops: usize,
    pub false_s: f64,
}

impl StopMatch {
    pub fn missed(&self) -> usize {
        self.stops - self.found
    }
}

/// Runs of `true` in `flags`: (first, one past the last) index.
fn runs(flags: &[bool]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut start = None;
    for (i, &f) in flags.iter().enumerate() {
        match (f, start) {
            (true, None) => start = Some(i),
            (false, Some(a)) => {
                out.push((a, i));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(a) = start {
        out.push((a, flags.len()));
    }
    out
}

/// Match the detected zero-velocity flags `detected` against the truth's `truth`, both at
/// the times `t` (s): truth stops of ≥ `min_stop_s` count, and detected stretches of
/// ≥ `min_false_s` that never touch a truth stop are false stops.
pub fn match_stops(
    t: &[f64],
    truth: &[bool],
    detected: &[bool],
    min_stop_s: f64,
    min_false_s: f64,
) -> StopMatch {
    let n = t.len().min(truth.len()).min(detected.len());
    let (t, truth, detected) = (&t[..n], &truth[..n], &detected[..n]);
    let span = |(a, b): (usize, usize)| if b > a { t[b - 1] - t[a] } else { 0.0 };
    let mut m = StopMatch::default();
    for r in runs(truth).into_iter().filter(|&r| span(r) >= min_stop_s) {
        m.stops += 1;
        let flagged = detected[r.0..r.1].iter().filter(|&&d| d).count();
        if 2 * flagged >= r.1 - r.0 {
            m.found += 1;
        }
    }
    for r in runs(detected)
        .into_iter()
        .filter(|&r| span(r) >= min_false_s)
    {
        if truth[r.0..r.1].iter().all(|&z| !z) {
            m.false_stops += 1;
            m.false_s += span(r);
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stops_are_found_missed_and_invented() {
        // 10 Hz: truth stops 1–3 s and 5–6 s and 8–8.5 s (too short to count).
        let t: Vec<f64> = (0..100).map(|k| k as f64 * 0.1).collect();
        let truth: Vec<bool> = t
            .iter()
            .map(|&x| (1.0..3.0).contains(&x) || (5.0..6.0).contains(&x) || (8.0..8.5).contains(&x))
            .collect();
        // Flags: most of the first stop, a sliver of the second, a false stop at 6.5–7.5 s.
        let det: Vec<bool> = t
            .iter()
            .map(|&x| (1.5..3.2).contains(&x) || (5.8..5.9).contains(&x) || (6.5..7.5).contains(&x))
            .collect();
        let m = match_stops(&t, &truth, &det, 0.9, 0.3);
        assert_eq!((m.stops, m.found, m.missed()), (2, 1, 1));
        assert_eq!(m.false_stops, 1);
        assert!((m.false_s - 0.9).abs() < 1e-9, "{}", m.false_s);
        // Flags that overrun a true stop are late, not false.
        let det2: Vec<bool> = t.iter().map(|&x| (1.0..4.0).contains(&x)).collect();
        assert_eq!(match_stops(&t, &truth, &det2, 0.9, 0.3).false_stops, 0);
    }
}
