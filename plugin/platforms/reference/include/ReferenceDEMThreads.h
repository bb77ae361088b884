#ifndef VIBRO_OPENMM_REFERENCE_DEM_THREADS_H_
#define VIBRO_OPENMM_REFERENCE_DEM_THREADS_H_

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <exception>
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
 * members are worker threads. run(f) calls f(k) once for every task k = 0..size()-1 and returns when
 * all are done. A task goes to whichever member claims it first (one shared counter per run), so a
 * member that the system has descheduled does not hold the others up: the calling thread runs the
 * tasks that nobody has claimed. Which member runs a task does not change what the task computes.
 *
 * A DEM step dispatches short tasks (tens of microseconds) several times per force evaluation, so
 * idle workers first poll for about 0.5 ms before they block on a condition variable, and member 0
 * polls about 50 us for the end of a task claimed by another member before it blocks. Polling yields
 * the core (sched_yield) between checks, so a member that polls does not keep a runnable member of
 * the same team (or another process) off a core. The integrator and force kernels of one Context
 * share one team (sharedTeam), so no idle team polls while another one works.
 */
class DEMThreadTeam {
public:
    /** @param numThreads  members, the calling thread included; <= 0: one per logical core */
    explicit DEMThreadTeam(int numThreads);
    ~DEMThreadTeam();
    int size() const {
        return numThreads;
    }
    /**
     * Run f(k) for k = 0..size()-1, each once, on the members that claim them (the calling thread
     * included); return when all are done and rethrow the first exception of any f(k).
     */
    void run(const std::function<void(int)>& f);
    /** The team of a Context (created on first use with numThreads members). */
    static std::shared_ptr<DEMThreadTeam> sharedTeam(OpenMM::ContextImpl& context, int numThreads);
private:
    void work();
    /** Claim and run tasks of run number generation until none is left unclaimed. */
    void runTasks(std::uint32_t generation);
    /** Wait until pred() holds: poll (yielding the core) for about spin, then block until a notify(). */
    template <class Pred>
    void waitFor(Pred pred, std::chrono::microseconds spin);
    /** Wake the blocked members (after a change of state, done or stop). */
    void notify();
    int numThreads;
    std::vector<std::thread> workers;
    std::atomic<const std::function<void(int)>*> task;
    // run number (high 32 bits) and the next unclaimed task of that run (low 32 bits)
    std::atomic<std::uint64_t> state;
    std::atomic<int> done, sleepers;
    std::atomic<bool> stop;
    std::mutex lock, errorLock;
    std::condition_variable wake;
    std::exception_ptr error; // the first exception of a task of the current run
};

} // namespace VibroOpenMM

#endif // VIBRO_OPENMM_REFERENCE_DEM_THREADS_H_
