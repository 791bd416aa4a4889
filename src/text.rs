//! Words a user types: the edit distance behind every "did you mean" (the configuration's
//! unknown keys, the codec's DBC names, the names below share one definition, so a typo is
//! judged the same wherever it is made), and the closed sets of named values (a detector, an
//! init mode, ...) that the command line and the configuration read with the same words.

/// Levenshtein distance in characters (insertions, deletions, substitutions).
pub fn levenshtein(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut diag = row[0];
        row[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let above = row[j + 1];
            row[j + 1] = if ca == *cb {
                diag
            } else {
                1 + diag.min(above).min(row[j])
            };
            diag = above;
        }
    }
    row[b.len()]
}

/// `" (did you mean 'x'?)"` for the name of `names` nearest `want` (case ignored, at most 3
/// edits away), else `""`.
pub fn did_you_mean<'a>(want: &str, names: impl IntoIterator<Item = &'a str>) -> String {
    let want = want.to_lowercase();
    names
        .into_iter()
        .map(|n| (levenshtein(&want, &n.to_lowercase()), n))
        .filter(|(d, _)| *d <= 3)
        .min()
        .map(|(_, n)| format!(" (did you mean '{n}'?)"))
        .unwrap_or_default()
}

/// A closed set of values with one word each: what the command line offers, the configuration
/// reads and the text outputs print (files written with serde keep their serde names, e.g. a
/// model's `per_profile`). Implemented with [`named!`](crate::named), which also gives
/// `FromStr` (the error lists the words) and `Display`.
pub trait Named: Copy + 'static {
    /// What a value is, for messages ("detector").
    const WHAT: &'static str;
    /// The values a user can name, in the order they are offered.
    const ALL: &'static [Self];
    fn name(self) -> &'static str;
}

/// The value of `T` named `s`, or an error listing the words and the nearest.
pub fn parse_named<T: Named>(s: &str) -> Result<T, String> {
    T::ALL
        .iter()
        .copied()
        .find(|v| v.name() == s)
        .ok_or_else(|| {
            let names: Vec<&str> = T::ALL.iter().map(|v| v.name()).collect();
            format!(
                "unknown {} '{s}'{}; expected one of {}",
                T::WHAT,
                did_you_mean(s, names.iter().copied()),
                names.join(", ")
            )
        })
}

/// `named!(Type, "what", [Variant => "word", ...], hidden [Variant => "word", ...])`: [`Named`],
/// `FromStr` and `Display` for a field-less enum. `hidden` variants have a word (for
/// printing) but are not offered and do not parse.
#[macro_export]
macro_rules! named {
    ($t:ty, $what:literal, [$($v:ident => $n:literal),+ $(,)?] $(, hidden [$($hv:ident => $hn:literal),+ $(,)?])?) => {
        impl $crate::text::Named for $t {
            const WHAT: &'static str = $what;
            const ALL: &'static [Self] = &[$(<$t>::$v),+];
            fn name(self) -> &'static str {
                match self {
                    $(<$t>::$v => $n,)+
                    $($(<$t>::$hv => $hn,)+)?
                }
            }
        }
        impl ::std::str::FromStr for $t {
            type Err = String;
            fn from_str(s: &str) -> Result<Self, String> {
                $crate::text::parse_named(s)
            }
        }
        impl ::std::fmt::Display for $t {
            fn fmt(&self, f: &mut ::std::fmt::Formatter<'_>) -> ::std::fmt::Result {
                f.write_str($crate::text::Named::name(*self))
            }
        }
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levenshtein_counts_edits() {
        assert_eq!(levenshtein("", ""), 0);
        assert_eq!(levenshtein("abc", ""), 3);
        assert_eq!(levenshtein("", "abc"), 3);
        assert_eq!(levenshtein("kitten", "sitting"), 3);
        assert_eq!(levenshtein("detecter", "detector"), 1);
        assert_eq!(levenshtein("ab", "ba"), 2);
        assert_eq!(levenshtein("γa", "γb"), 1);
    }

    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    enum Colour {
        Red,
        DarkBlue,
        Secret,
    }
    crate::named!(Colour, "colour", [Red => "red", DarkBlue => "dark-blue"], hidden [Secret => "secret"]);

    #[test]
    fn named_values_parse_print_and_explain() {
        assert_eq!("dark-blue".parse::<Colour>(), Ok(Colour::DarkBlue));
        assert_eq!(Colour::Red.to_string(), "red");
        assert_eq!(Colour::Secret.to_string(), "secret");
        assert_eq!(
            "secret".parse::<Colour>(),
            Err("unknown colour 'secret'; expected one of red, dark-blue".into()),
            "a hidden value is not offered"
        );
        assert_eq!(
            "darkblue".parse::<Colour>(),
            Err("unknown colour 'darkblue' (did you mean 'dark-blue'?); expected one of red, dark-blue".into())
        );
        assert_eq!(
            did_you_mean("lstn", ["lstm", "amvd"]),
            " (did you mean 'lstm'?)"
        );
        assert_eq!(did_you_mean("kalman", ["lstm", "amvd"]), "");
    }
}
