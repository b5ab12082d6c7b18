//! Settings chosen by name on the command line and in configs (a loss, an optimizer), from one fixed table per
//! type, so that parsing, printing and the list of known names cannot drift apart.

/// A setting with a fixed table of names.
pub trait Named: Copy + PartialEq + 'static {
    /// Every value with its name, in the order they are listed to a user.
    const NAMES: &'static [(&'static str, Self)];

    /// The value's name (`?` for a value missing from [`Named::NAMES`]).
    fn name(self) -> &'static str {
        Self::NAMES.iter().find(|(_, v)| *v == self).map_or("?", |(n, _)| n)
    }

    /// The value named `name`, if any.
    fn from_name(name: &str) -> Option<Self> {
        Self::NAMES.iter().find(|(n, _)| *n == name).map(|(_, v)| *v)
    }

    /// The known names, comma-separated (for an error message).
    fn known() -> String {
        Self::NAMES.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
    }
}

#[cfg(test)]
mod tests {
    use super::Named;

    #[derive(Debug, Clone, Copy, PartialEq)]
    enum Shape {
        Round,
        Square,
        Unlisted,
    }

    impl Named for Shape {
        const NAMES: &'static [(&'static str, Shape)] = &[("round", Shape::Round), ("square", Shape::Square)];
    }

    #[test]
    fn names_round_trip_and_list() {
        assert_eq!(Shape::from_name("square"), Some(Shape::Square));
        assert_eq!(Shape::Round.name(), "round");
        assert_eq!((Shape::from_name("oval"), Shape::Unlisted.name()), (None, "?"));
        assert_eq!(Shape::known(), "round, square");
    }
}
