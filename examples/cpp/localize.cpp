// localize.cpp: the C++ wrapper (semloc.hpp) end to end, doing what examples/c/localize.c
// does: open a map, read the queries `map-tools export-queries` dumped for it, localize
// every one, print `name qw qx qy qz tx ty tz` for each localized query, in query order,
// byte for byte as `map-tools localize -o POSES` writes them. With --odometry, the queries
// are one drive tracked by a semloc::Tracker, as `map-tools localize --sequence` does (the
// file: `name_from name_to qw qx qy qz tx ty tz` per line, x_to = R * x_from + t).
//
//   localize MAP QUERIES.bin [THREADS] [--odometry ODOMETRY.txt]
//
// Build (see capi/README.md):
//   c++ -std=c++17 -Iinclude -Iexamples/cpp examples/cpp/localize.cpp
//       target/release/libsemloc.a -lpthread -ldl -lm
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iostream>
#include <map>
#include <optional>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "semloc.hpp"

namespace {

// One query of the dump (format: map-tools/src/cmd/export_queries.rs).
struct DumpedQuery {
    std::string name;
    std::uint32_t model = 0, width = 0, height = 0;
    std::vector<double> params;
    std::vector<float> keypoints;
    std::vector<std::uint8_t> descriptors;
    std::vector<float> global;
    bool has_candidates = false;
    std::vector<std::uint32_t> candidates;
    std::uint32_t label_width = 0, label_height = 0;
    std::vector<std::uint8_t> labels;
};

class Dump {
   public:
    explicit Dump(const std::string &path) : in_(path, std::ios::binary) {
        if (!in_) throw std::runtime_error("cannot open " + path);
        char magic[8];
        in_.read(magic, 8);
        if (!in_ || std::memcmp(magic, "SEMLOCQ1", 8) != 0) throw std::runtime_error("not a query dump: " + path);
        count = u32();
        descriptor_kind = u32();
        descriptor_dim = u32();
    }

    DumpedQuery next() {
        DumpedQuery q;
        q.name.resize(u32());
        in_.read(q.name.data(), static_cast<std::streamsize>(q.name.size()));
        q.model = u32();
        q.width = u32();
        q.height = u32();
        array(q.params, u32());
        array(q.keypoints, std::size_t{u32()} * 2);
        array(q.descriptors, u32());
        array(q.global, u32());
        std::uint32_t candidates = u32();
        q.has_candidates = candidates != UINT32_MAX;
        if (q.has_candidates) array(q.candidates, candidates);
        q.label_width = u32();
        q.label_height = u32();
        array(q.labels, std::size_t{q.label_width} * q.label_height);
        if (!in_) throw std::runtime_error("the query dump is truncated");
        return q;
    }

    std::uint32_t count = 0, descriptor_kind = 0, descriptor_dim = 0;

   private:
    std::uint32_t u32() {
        unsigned char b[4] = {};
        in_.read(reinterpret_cast<char *>(b), 4);
        return std::uint32_t{b[0]} | std::uint32_t{b[1]} << 8 | std::uint32_t{b[2]} << 16 | std::uint32_t{b[3]} << 24;
    }

    // Little-endian elements, read as the host's (little-endian: checked in main).
    template <class T>
    void array(std::vector<T> &out, std::size_t count) {
        out.resize(count);
        in_.read(reinterpret_cast<char *>(out.data()), static_cast<std::streamsize>(count * sizeof(T)));
    }

    std::ifstream in_;
};

// The odometry file's steps, by the frame they lead to: (from, motion).
std::map<std::string, std::pair<std::string, semloc_pose>> read_odometry(const std::string &path) {
    std::ifstream in(path);
    if (!in) throw std::runtime_error("cannot open " + path);
    std::map<std::string, std::pair<std::string, semloc_pose>> steps;
    std::string line;
    while (std::getline(in, line)) {
        if (line.empty() || line[0] == '#' || line.find_first_not_of(" \t\r") == std::string::npos) continue;
        std::istringstream fields(line);
        std::string from, to;
        semloc_pose motion{};
        fields >> from >> to;
        for (double &v : motion.quat_wxyz) fields >> v;
        for (double &v : motion.translation) fields >> v;
        if (!fields) throw std::runtime_error(path + ": a line is not `name_from name_to qw qx qy qz tx ty tz`");
        steps[to] = {from, motion};
    }
    return steps;
}

}  // namespace

int main(int argc, char **argv) {
    std::vector<std::string> positional;
    std::optional<std::string> odometry_path;
    for (int i = 1; i < argc; i++) {
        if (std::strcmp(argv[i], "--odometry") == 0 && i + 1 < argc) {
            odometry_path = argv[++i];
        } else {
            positional.emplace_back(argv[i]);
        }
    }
    if (positional.size() < 2 || positional.size() > 3) {
        std::cerr << "usage: " << argv[0] << " MAP QUERIES.bin [THREADS] [--odometry ODOMETRY.txt]\n";
        return 2;
    }
    const std::uint16_t probe = 1;
    if (*reinterpret_cast<const unsigned char *>(&probe) != 1) {
        std::cerr << "error: the query dump is little-endian; this host is not\n";
        return 1;
    }
    try {
        semloc::check_abi();
        semloc::Map map(positional[0], /*verify=*/true);
        const semloc_map_info info = map.info();
        semloc_config config = semloc::default_config();
        if (positional.size() == 3) {
            config.threads = static_cast<std::uint32_t>(std::strtoul(positional[2].c_str(), nullptr, 10));
        }
        // Frame by frame, or a drive through the tracker.
        std::optional<semloc::Localizer> localizer;
        std::optional<semloc::Tracker> tracker;
        std::map<std::string, std::pair<std::string, semloc_pose>> odometry;
        if (odometry_path) {
            odometry = read_odometry(*odometry_path);
            tracker.emplace(map, config, semloc_tracker_options_default(), 8);
        } else {
            localizer.emplace(map, config, 8);
        }

        Dump dump(positional[1]);
        if (dump.descriptor_kind != info.descriptor_kind || dump.descriptor_dim != info.descriptor_dim) {
            throw std::runtime_error("the dump was exported for another map");
        }
        std::uint32_t localized = 0;
        std::string previous;  // the query before this one ("" before the first)
        for (std::uint32_t i = 0; i < dump.count; i++) {
            const DumpedQuery d = dump.next();
            semloc::Query query;
            query.camera = {d.model, d.width, d.height, d.params};
            query.keypoints = d.keypoints;
            query.descriptors = d.descriptors;
            query.global = d.global;
            query.has_candidates = d.has_candidates;
            query.candidates = d.candidates;
            query.labels = {d.labels, d.label_width, d.label_height, d.label_width};
            const semloc_pose *step = nullptr;
            // A step counts only from the query just before its target.
            auto found = odometry.find(d.name);
            if (found != odometry.end() && i > 0 && found->second.first == previous) step = &found->second.second;
            previous = d.name;
            const semloc::Expected<semloc::Localization> result =
                tracker ? tracker->track(query, step) : localizer->localize(query);
            if (!result) {
                std::cerr << d.name << ": " << result.error().what() << " (" << result.error().status_name() << ")\n";
            } else if (result->localized()) {
                std::cout << d.name << ' ' << result->pose_text() << '\n';
                localized++;
            }
        }
        std::cerr << "localized " << localized << "/" << dump.count << " queries (libsemloc " << semloc_version()
                  << ")\n";
    } catch (const semloc::Error &e) {
        std::cerr << "error: " << e.what() << " (" << e.status_name() << ")\n";
        return 1;
    } catch (const std::exception &e) {
        std::cerr << "error: " << e.what() << "\n";
        return 1;
    }
    return 0;
}
