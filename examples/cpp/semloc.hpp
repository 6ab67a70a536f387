// semloc.hpp: a header-only C++17 wrapper of the C ABI (include/semloc.h).
//
// - semloc::Map and semloc::Localizer own their handles (RAII, movable, not copyable).
//   A Localizer holds its own reference to the map: the Map may be destroyed first.
// - Setting up (opening a map, building a localizer) throws semloc::Error on failure.
// - Localizer::localize does not throw and does not allocate on success: it returns an
//   Expected<Localization>, either a view of the result or the Error (status + message).
// - Query buffers are borrowed for the call as semloc::Span (pointer + size): from a
//   std::vector, a std::array, an OpenCV Mat's data, a ROS message's arrays.
// - Threads: one Map may be shared by any number of threads; one Localizer per thread.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <utility>
#include <variant>
#include <vector>

#include "semloc.h"

namespace semloc {

/// The calling thread's last error (semloc_last_error).
inline std::string last_error() {
    std::size_t length = semloc_last_error(nullptr, 0);
    std::string message(length, '\0');
    // The string's buffer holds length + 1 bytes (the terminating NUL).
    semloc_last_error(message.data(), length + 1);
    return message;
}

/// A failed call: its status and message.
class Error : public std::runtime_error {
   public:
    Error(semloc_status status, const std::string &message)
        : std::runtime_error(message), status_(status) {}
    /// The status the call returned.
    semloc_status status() const noexcept { return status_; }
    /// The status's C name (SEMLOC_QUERY, ...).
    const char *status_name() const noexcept { return semloc_status_name(status_); }

   private:
    semloc_status status_;
};

/// Throws the thread's last error unless `status` is SEMLOC_OK.
inline void check(semloc_status status) {
    if (status != SEMLOC_OK) throw Error(status, last_error());
}

/// Throws unless the library linked implements this header's ABI.
inline void check_abi() {
    if (!semloc_abi_compatible()) {
        throw std::runtime_error("libsemloc " + std::string(semloc_version()) + " implements ABI " +
                                 std::to_string(semloc_abi_version()) + ", this program was built for ABI " +
                                 std::to_string(SEMLOC_ABI_VERSION));
    }
}

/// A borrowed array: pointer and element count (C++20's std::span, for C++17).
template <class T>
struct Span {
    const T *data = nullptr;
    std::size_t size = 0;

    constexpr Span() = default;
    constexpr Span(const T *data_, std::size_t size_) : data(data_), size(size_) {}
    /// Any contiguous container: std::vector, std::array, std::string_view-like types.
    template <class Container, class = decltype(std::declval<const Container &>().data())>
    Span(const Container &c) : data(c.data()), size(c.size()) {}

    const T *begin() const noexcept { return data; }
    const T *end() const noexcept { return data + size; }
    bool empty() const noexcept { return size == 0; }
};

/// The default configuration (semloc_config_default): the runtime's defaults.
inline semloc_config default_config() {
    semloc_config config{};
    check(semloc_config_default(&config));
    return config;
}

/// An open map file.
class Map {
   public:
    /// Opens `path`; `verify` checks every byte (O(n)), else the O(1) checks only.
    explicit Map(const std::string &path, bool verify = true) {
        check(semloc_map_open(path.c_str(), verify ? SEMLOC_MAP_VERIFY : 0, &map_));
    }
    Map(Map &&other) noexcept : map_(std::exchange(other.map_, nullptr)) {}
    Map &operator=(Map &&other) noexcept {
        std::swap(map_, other.map_);
        return *this;
    }
    Map(const Map &) = delete;
    Map &operator=(const Map &) = delete;
    ~Map() { semloc_map_free(map_); }

    /// The C handle.
    const semloc_map *get() const noexcept { return map_; }

    /// What the map holds (descriptor encoding, images, global descriptor dimension, labels).
    semloc_map_info info() const {
        semloc_map_info info{};
        check(semloc_map_get_info(map_, &info));
        return info;
    }

   private:
    semloc_map *map_ = nullptr;
};

/// The camera of a query: a COLMAP model id, the image size, the parameters.
struct Camera {
    std::uint32_t model = 0;
    std::uint32_t width = 0;
    std::uint32_t height = 0;
    Span<double> params;
};

/// A label image: one Cityscapes trainId per pixel, rows `stride` bytes apart (0: `width`).
struct LabelImage {
    Span<std::uint8_t> data;
    std::uint32_t width = 0;
    std::uint32_t height = 0;
    std::uint32_t stride = 0;
};

/// One frame to localize; every buffer is borrowed for the call.
struct Query {
    Camera camera;
    /// x, y pixels per keypoint: 2 floats each.
    Span<float> keypoints;
    /// One descriptor per keypoint in the map's encoding.
    Span<std::uint8_t> descriptors;
    /// Global descriptor (empty: none).
    Span<float> global;
    /// Candidate map images (used when `has_candidates`).
    Span<std::uint32_t> candidates;
    bool has_candidates = false;
    /// Label image (empty data: none).
    LabelImage labels;
    /// Prior, or nullptr.
    const semloc_prior *prior = nullptr;

    /// The C struct pointing at the same buffers.
    semloc_query to_c() const noexcept {
        static const std::uint32_t no_candidates[1] = {0};
        semloc_query q{};
        q.camera_model = camera.model;
        q.width = camera.width;
        q.height = camera.height;
        q.camera_params = camera.params.data;
        q.num_camera_params = camera.params.size;
        q.keypoints = keypoints.data;
        q.num_keypoints = keypoints.size / 2;
        q.descriptors = descriptors.data;
        q.descriptors_len = descriptors.size;
        q.global = global.empty() ? nullptr : global.data;
        q.global_len = global.size;
        if (has_candidates) {
            q.candidates = candidates.empty() ? no_candidates : candidates.data;
            q.num_candidates = candidates.size;
        }
        if (!labels.data.empty()) {
            q.labels = labels.data.data;
            q.labels_len = labels.data.size;
            q.label_width = labels.width;
            q.label_height = labels.height;
            q.label_stride = labels.stride != 0 ? labels.stride : labels.width;
        }
        q.prior = prior;
        return q;
    }
};

/// A view of a localization result, valid until the next localize call on its localizer.
class Localization {
   public:
    explicit Localization(const semloc_result *result) noexcept : r_(result) {}
    /// Whether a pose is reported.
    bool localized() const noexcept { return r_->outcome == SEMLOC_LOCALIZED; }
    /// The reported pose (world to camera, COLMAP); meaningful when localized().
    const semloc_pose &pose() const noexcept { return r_->pose; }
    /// The pose as map-tools writes it: `qw qx qy qz tx ty tz`.
    std::string pose_text() const {
        std::array<char, SEMLOC_POSE_TEXT_MAX> text{};
        check(semloc_format_pose(&r_->pose, text.data(), text.size(), nullptr));
        return std::string(text.data());
    }
    /// The top candidates, in retrieval order.
    Span<semloc_candidate> candidates() const noexcept { return {r_->candidates, r_->num_candidates}; }
    /// Every field.
    const semloc_result &raw() const noexcept { return *r_; }
    const semloc_result *operator->() const noexcept { return r_; }

   private:
    const semloc_result *r_;
};

/// A value or an Error, without exceptions (C++23's std::expected, for C++17).
template <class T>
class Expected {
   public:
    Expected(T value) : v_(std::move(value)) {}
    Expected(Error error) : v_(std::move(error)) {}
    bool has_value() const noexcept { return v_.index() == 0; }
    explicit operator bool() const noexcept { return has_value(); }
    /// The value; throws the Error when there is none.
    const T &value() const {
        if (!has_value()) throw std::get<1>(v_);
        return std::get<0>(v_);
    }
    const T *operator->() const { return &value(); }
    /// The Error; only when !has_value().
    const Error &error() const { return std::get<1>(v_); }

   private:
    std::variant<T, Error> v_;
};

/// A localizer over a map: use it from one thread at a time.
class Localizer {
   public:
    /// Builds a localizer; keeps up to `max_candidates` candidates of each result.
    explicit Localizer(const Map &map, const semloc_config &config = default_config(),
                       std::size_t max_candidates = 16)
        : candidates_(max_candidates) {
        check(semloc_localizer_new(map.get(), &config, &localizer_));
    }
    Localizer(Localizer &&other) noexcept
        : localizer_(std::exchange(other.localizer_, nullptr)),
          candidates_(std::move(other.candidates_)),
          result_(other.result_) {}
    Localizer &operator=(Localizer &&other) noexcept {
        std::swap(localizer_, other.localizer_);
        std::swap(candidates_, other.candidates_);
        std::swap(result_, other.result_);
        return *this;
    }
    Localizer(const Localizer &) = delete;
    Localizer &operator=(const Localizer &) = delete;
    ~Localizer() { semloc_localizer_free(localizer_); }

    /// Localizes one query. Does not allocate when the call succeeds (localized or not);
    /// a refused query gives the Error (status and message).
    Expected<Localization> localize(const Query &query) {
        const semloc_query q = query.to_c();
        result_ = semloc_result{};
        result_.candidates = candidates_.data();
        result_.candidates_capacity = candidates_.size();
        semloc_status status = semloc_localize(localizer_, &q, &result_);
        if (status != SEMLOC_OK) return Error(status, last_error());
        return Localization(&result_);
    }

    /// The C handle.
    semloc_localizer *get() noexcept { return localizer_; }

   private:
    semloc_localizer *localizer_ = nullptr;
    std::vector<semloc_candidate> candidates_;
    semloc_result result_{};
};

/// A tracker over a map: one drive's frames in order, the last accepted pose carried by
/// the odometry as the next frame's prior (semloc_track). Use it from one thread at a time.
class Tracker {
   public:
    /// Builds a tracker (a localizer of its own); keeps up to `max_candidates` candidates.
    explicit Tracker(const Map &map, const semloc_config &config = default_config(),
                     const semloc_tracker_options &options = semloc_tracker_options_default(),
                     std::size_t max_candidates = 16)
        : candidates_(max_candidates) {
        check(semloc_tracker_new(map.get(), &config, &options, &tracker_));
    }
    Tracker(Tracker &&other) noexcept
        : tracker_(std::exchange(other.tracker_, nullptr)),
          candidates_(std::move(other.candidates_)),
          result_(other.result_),
          info_(other.info_) {}
    Tracker &operator=(Tracker &&other) noexcept {
        std::swap(tracker_, other.tracker_);
        std::swap(candidates_, other.candidates_);
        std::swap(result_, other.result_);
        std::swap(info_, other.info_);
        return *this;
    }
    Tracker(const Tracker &) = delete;
    Tracker &operator=(const Tracker &) = delete;
    ~Tracker() { semloc_tracker_free(tracker_); }

    /// Localizes the next frame. `odometry`: the camera's motion since the previous frame
    /// (x_this = R * x_previous + t), nullptr at a drive's first frame or after a gap;
    /// `query.prior`: the frame's GNSS fix, or nullptr. Does not allocate when the call
    /// succeeds; a refused frame gives the Error and leaves the tracker as it was.
    Expected<Localization> track(const Query &query, const semloc_pose *odometry) {
        const semloc_query q = query.to_c();
        result_ = semloc_result{};
        result_.candidates = candidates_.data();
        result_.candidates_capacity = candidates_.size();
        semloc_status status = semloc_track(tracker_, &q, odometry, &result_, &info_);
        if (status != SEMLOC_OK) return Error(status, last_error());
        return Localization(&result_);
    }

    /// What the last track() did: the prior's source, the prediction, the failures in a row.
    const semloc_track_info &info() const noexcept { return info_; }

    /// Forgets the drive.
    void reset() { check(semloc_tracker_reset(tracker_)); }

    /// The C handle.
    semloc_tracker *get() noexcept { return tracker_; }

   private:
    semloc_tracker *tracker_ = nullptr;
    std::vector<semloc_candidate> candidates_;
    semloc_result result_{};
    semloc_track_info info_{};
};

}  // namespace semloc
