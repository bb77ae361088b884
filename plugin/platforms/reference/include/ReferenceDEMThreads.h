#ifndef VIBRO_OPENMM_REFERENCE_DEM_THREADS_H_
#define VIBRO_OPENMM_REFERENCE_DEM_THREADS_H_

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <functional>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

namespace OpenMM {
class ContextImpl;
}

namespace VibroOpenMM {

/**
 * A team of threads for the CPU kernels of one Context: the calling thread is member 0, the other
 * members are worker threads. run(f) calls f(t) once on every member t and returns when all are done;
 * barrier() synchronises the members inside a task.
 *
 * A DEM step dispatches short tasks (tens of microseconds) several times per force evaluation, so
 * idle workers first spin on an atomic counter (about 0.5 ms) before they block on a condition
 * variable, and the waits at a barrier or for the end of a task spin about 50 us before they block.
 * The integrator and force kernels of one Context share one team (sharedTeam), so no idle team
 * spins while another one works.
 */
class DEMThreadTeam {
public:
    /** @param numThreads  members, the calling thread included; <= 0: one per logical core */
    explicit DEMThreadTeam(int numThreads);
    ~DEMThreadTeam();
    int size() const {
        return numThreads;
    }
    /** Run f(t) for t = 0..size()-1, f(0) in the calling thread; an exception of f(0) is rethrown. */
    void run(const std::function<void(int)>& f);
    /** Wait inside a task until every member has reached the barrier. */
    void barrier();
    /** The team of a Context (created on first use with numThreads members). */
    static std::shared_ptr<DEMThreadTeam> sharedTeam(OpenMM::ContextImpl& context, int numThreads);
private:
    void work(int thread);
    /** Wait until pred() holds: spin for about spin, then block until a notify(). */
    template <class Pred>
    void waitFor(Pred pred, std::chrono::microseconds spin);
    /** Wake the blocked members (after a change of generation, remaining, barrierGeneration or stop). */
    void notify();
    int numThreads;
    std::vector<std::thread> workers;
    const std::function<void(int)>* task;
    std::atomic<unsigned> generation, barrierGeneration;
    std::atomic<int> remaining, barrierCount, sleepers;
    std::atomic<bool> stop;
    std::mutex lock;
    std::condition_variable wake;
};

} // namespace VibroOpenMM

#endif // VIBRO_OPENMM_REFERENCE_DEM_THREADS_H_
