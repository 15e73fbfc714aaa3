// S-expression tokenizer and the walk from its tree to BddlProblem.
#include "cpp/tasks/bddl.h"

#include <algorithm>
#include <cctype>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace hiroc::tasks {
namespace {

struct Node {
  std::string atom;  // set for atoms
  std::vector<Node> items;
  bool is_atom = false;
  const std::string& Head() const {
    static const std::string kEmpty;
    return !items.empty() && items[0].is_atom ? items[0].atom : kEmpty;
  }
};

class Parser {
 public:
  Parser(const std::string& text, const std::string& source) : text_(text), source_(source) {}

  Node ParseAll() {
    SkipSpace();
    Node root = ParseNode();
    SkipSpace();
    if (pos_ != text_.size()) Fail("unexpected text after the problem");
    return root;
  }

 private:
  [[noreturn]] void Fail(const std::string& what) const {
    const int line = 1 + static_cast<int>(std::count(text_.begin(), text_.begin() + pos_, '\n'));
    throw std::invalid_argument(source_ + ":" + std::to_string(line) + ": " + what);
  }
  void SkipSpace() {
    while (pos_ < text_.size()) {
      if (std::isspace(static_cast<unsigned char>(text_[pos_]))) {
        ++pos_;
      } else if (text_[pos_] == ';') {  // comment to end of line
        while (pos_ < text_.size() && text_[pos_] != '\n') ++pos_;
      } else {
        break;
      }
    }
  }
  Node ParseNode() {
    if (pos_ >= text_.size()) Fail("unexpected end of file (unbalanced parentheses)");
    Node n;
    if (text_[pos_] == '(') {
      ++pos_;
      for (;;) {
        SkipSpace();
        if (pos_ >= text_.size()) Fail("unexpected end of file (unbalanced parentheses)");
        if (text_[pos_] == ')') {
          ++pos_;
          return n;
        }
        n.items.push_back(ParseNode());
      }
    }
    if (text_[pos_] == ')') Fail("unexpected ')'");
    const size_t start = pos_;
    while (pos_ < text_.size() && !std::isspace(static_cast<unsigned char>(text_[pos_])) &&
           text_[pos_] != '(' && text_[pos_] != ')')
      ++pos_;
    n.is_atom = true;
    n.atom = text_.substr(start, pos_ - start);
    return n;
  }

  const std::string& text_;
  const std::string& source_;
  size_t pos_ = 0;
};

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

double Number(const Node& n, const std::string& source) {
  try {
    if (n.is_atom) return std::stod(n.atom);
  } catch (const std::exception&) {
  }
  throw std::invalid_argument(source + ": expected a number, got '" + n.atom + "'");
}

// PDDL typed list "a b - type c - type" -> entities
std::vector<Entity> Entities(const Node& section, const std::string& source) {
  std::vector<Entity> out;
  std::vector<std::string> pending;
  const auto& it = section.items;
  for (size_t i = 1; i < it.size(); ++i) {
    if (!it[i].is_atom)
      throw std::invalid_argument(source + ": malformed entity list in " + section.Head());
    if (it[i].atom != "-") {
      pending.push_back(it[i].atom);
      continue;
    }
    if (pending.empty() || i + 1 >= it.size() || !it[i + 1].is_atom)
      throw std::invalid_argument(source + ": malformed entity list in " + section.Head());
    for (auto& name : pending) out.push_back({name, it[i + 1].atom});
    pending.clear();
    ++i;
  }
  if (!pending.empty())
    throw std::invalid_argument(source + ": entities without a type in " + section.Head());
  return out;
}

Predicate ToPredicate(const Node& n, const std::string& source) {
  if (n.is_atom || n.items.empty() || !n.items[0].is_atom)
    throw std::invalid_argument(source + ": malformed predicate");
  Predicate p{Lower(n.items[0].atom), {}};
  for (size_t i = 1; i < n.items.size(); ++i) {
    if (!n.items[i].is_atom) throw std::invalid_argument(source + ": nested predicate argument");
    p.args.push_back(n.items[i].atom);
  }
  return p;
}

Region ToRegion(const Node& n, const std::string& source) {
  if (n.items.empty() || !n.items[0].is_atom)
    throw std::invalid_argument(source + ": malformed region");
  Region r;
  r.name = n.items[0].atom;
  for (size_t i = 1; i < n.items.size(); ++i) {
    const Node& f = n.items[i];
    const std::string& key = f.Head();
    if (key == ":target" && f.items.size() == 2) {
      r.target = f.items[1].atom;
    } else if ((key == ":ranges" || key == ":yaw_rotation") && f.items.size() == 2) {
      for (const Node& tuple : f.items[1].items) {
        if (key == ":ranges" && tuple.items.size() == 4) {
          r.ranges.push_back({Number(tuple.items[0], source), Number(tuple.items[1], source),
                              Number(tuple.items[2], source), Number(tuple.items[3], source)});
        } else if (key == ":yaw_rotation" && tuple.items.size() == 2) {
          r.yaw.push_back({Number(tuple.items[0], source), Number(tuple.items[1], source)});
        } else {
          throw std::invalid_argument(source + ": region '" + r.name + "' has a malformed " + key);
        }
      }
    }
  }
  if (r.target.empty())
    throw std::invalid_argument(source + ": region '" + r.name + "' has no :target");
  return r;
}

}  // namespace

BddlProblem ParseBddl(const std::string& text, const std::string& source) {
  const Node root = Parser(text, source).ParseAll();
  if (root.Head() != "define") throw std::invalid_argument(source + ": expected (define ...)");
  BddlProblem p;
  bool has_goal = false;
  for (size_t i = 1; i < root.items.size(); ++i) {
    const Node& s = root.items[i];
    const std::string& key = s.Head();
    if (key == "problem" && s.items.size() == 2) {
      p.problem = s.items[1].atom;
    } else if (key == ":language") {
      for (size_t j = 1; j < s.items.size(); ++j)
        p.language += (j > 1 ? " " : "") + s.items[j].atom;
    } else if (key == ":regions") {
      for (size_t j = 1; j < s.items.size(); ++j) p.regions.push_back(ToRegion(s.items[j], source));
    } else if (key == ":fixtures") {
      p.fixtures = Entities(s, source);
    } else if (key == ":objects") {
      p.objects = Entities(s, source);
    } else if (key == ":obj_of_interest") {
      for (size_t j = 1; j < s.items.size(); ++j) p.objects_of_interest.push_back(s.items[j].atom);
    } else if (key == ":init") {
      for (size_t j = 1; j < s.items.size(); ++j) p.init.push_back(ToPredicate(s.items[j], source));
    } else if (key == ":goal" && s.items.size() == 2) {
      const Node& g = s.items[1];
      has_goal = true;
      if (Lower(g.Head()) == "and") {
        for (size_t j = 1; j < g.items.size(); ++j) p.goal.push_back(ToPredicate(g.items[j], source));
      } else {
        p.goal.push_back(ToPredicate(g, source));
      }
    }
  }
  if (!has_goal || p.goal.empty()) throw std::invalid_argument(source + ": no (:goal ...)");
  return p;
}

BddlProblem ReadBddlFile(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::invalid_argument(path + ": cannot open BDDL file");
  std::stringstream ss;
  ss << in.rdbuf();
  return ParseBddl(ss.str(), path);
}

}  // namespace hiroc::tasks
